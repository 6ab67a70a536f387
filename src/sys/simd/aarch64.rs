//! The aarch64 kernels (little-endian only). Each `unsafe fn` documents what its caller must
//! guarantee; the safe wrappers in the parent module check it.
//!
//! - `Neon` (Armv8.0, every aarch64 core): integer matching by widening multiplies
//!   (`umull`/`smull`, u8 x u8 -> u16) and pairwise widening accumulates (`uadalp`/`sadalp`,
//!   u16 -> u32) on whole 16-byte blocks of a query row and a db row, reduced across the 4
//!   accumulator lanes at the end of the row pair; f32 matching and the retrieval dot
//!   products with `fmla` (f32x4 FMA).
//! - `NeonDotprod` (Armv8.2 dot product, "dotprod"): integer matching with `udot`/`sdot` by
//!   element (4 bytes x 4 bytes -> 1 lane, 4 lanes = 4 query descriptors against one db
//!   descriptor). The dot-product intrinsics are not stable in Rust, so each instruction is
//!   one register-only `asm!` in [`dot_lane`]; the rest is the `Neon` code.
//!
//! Integer layouts (`row16` = `dim` rounded up to 16 bytes, zero padded; db tiles of a
//! `dim % 16 != 0` map are copied padded by `matching`):
//! - `Neon`: query rows of `row16` bytes, groups of 4 rows; db rows of `row16` bytes.
//! - `NeonDotprod`: groups of 4 query lanes; for group `g` and 4-byte chunk `k`, 16 bytes
//!   `[lane][4 bytes]` at `(g * row16 / 4 + k) * 16`; db rows of `row16` bytes.
//!
//! Both compute the exact dot product `a.b` (u8 x u8 or i8 x i8, no operand offset), so the
//! row correction is `|b|^2` and the score `2 a.b - |b|^2 = |q|^2 - dist`.

use super::{BestF32, BestInt, DOT_LANES, IntTile, scalar_correction};
use std::arch::aarch64::*;
use std::arch::asm;

/// Db rows per register block of the `Neon` integer kernel (one group of 4 query rows):
/// 16 accumulators, 4 query and 4 db registers, 2 products in flight.
const DB_BLOCK_NEON: usize = 4;

// ---------------------------------------------------------------- vector loads and stores

/// The 32-bit lane types of the best-so-far arrays: any bit pattern is a valid value, so a
/// vector of lanes can be stored into them.
trait Lane32: Copy {}
impl Lane32 for i32 {}
impl Lane32 for u32 {}
impl Lane32 for f32 {}

/// `v[at..at + 4]` as one vector. The slice is bounds-checked (once per vector, outside the
/// inner loops), so the load is the only unsafe operation.
#[inline]
#[target_feature(enable = "neon")]
fn load4<T: Lane32>(v: &[T], at: usize) -> uint32x4_t {
    let lanes = &v[at..at + 4];
    // SAFETY: `lanes` is 4 readable, 4-byte-aligned 32-bit values.
    unsafe { vld1q_u32(lanes.as_ptr().cast()) }
}

/// Stores `x` into `v[at..at + 4]` (bounds-checked like [`load4`]).
#[inline]
#[target_feature(enable = "neon")]
fn store4<T: Lane32>(v: &mut [T], at: usize, x: uint32x4_t) {
    let lanes = &mut v[at..at + 4];
    // SAFETY: `lanes` is 16 writable, 4-byte-aligned bytes, exclusively borrowed; every bit
    // pattern is a valid `T` (`Lane32`).
    unsafe { vst1q_u32(lanes.as_mut_ptr().cast(), x) }
}

/// `bytes[at..at + 16]` as one vector (bounds-checked like [`load4`]).
#[inline]
#[target_feature(enable = "neon")]
fn load16(bytes: &[u8], at: usize) -> uint8x16_t {
    let block = &bytes[at..at + 16];
    // SAFETY: `block` is 16 readable bytes (byte loads need no alignment).
    unsafe { vld1q_u8(block.as_ptr()) }
}

/// Pulls `lines` cache lines of `bytes`, starting at line `from`, into L2 (clamped to the
/// slice). A hint: no memory is read architecturally.
#[inline]
fn prefetch_lines(bytes: &[u8], from: usize, lines: usize) {
    let start = from.saturating_mul(64).min(bytes.len());
    let end = from.saturating_add(lines).saturating_mul(64).min(bytes.len());
    let mut at = start;
    while at < end {
        let address = bytes[at..].as_ptr();
        // SAFETY: `prfm` is a hint: it never faults, reads nothing architecturally, writes no
        // register, memory or flag; `address` lies inside `bytes` anyway.
        unsafe { asm!("prfm pldl2keep, [{0}]", in(reg) address, options(nostack, readonly, preserves_flags)) };
        at += 64;
    }
}

// ---------------------------------------------------------------- row corrections

/// `c = |b|^2 + sum_factor * sum(b)` per row, exactly: squares by `umull`/`smull` (u16/i16,
/// at most `255^2` or `128^2`) accumulated pairwise into 32-bit lanes, sums by
/// `uaddlp`/`saddlp`; a tail shorter than 16 bytes by the scalar reference.
///
/// Panics if `rows` is shorter than `out.len() * dim` (the caller asserts it first).
#[target_feature(enable = "neon")]
pub(super) fn neon_row_corrections(rows: &[u8], dim: usize, signed: bool, sum_factor: i32, out: &mut [i32]) {
    let full = dim / 16 * 16;
    for (i, c) in out.iter_mut().enumerate() {
        let row = &rows[i * dim..(i + 1) * dim];
        let (mut norm, mut sum) = (vdupq_n_s32(0), vdupq_n_s32(0));
        let mut at = 0;
        while at < full {
            let bytes = load16(row, at);
            if signed {
                let b = vreinterpretq_s8_u8(bytes);
                norm = vpadalq_s16(norm, vmull_s8(vget_low_s8(b), vget_low_s8(b)));
                norm = vpadalq_s16(norm, vmull_high_s8(b, b));
                sum = vpadalq_s16(sum, vpaddlq_s8(b));
            } else {
                let mut n = vreinterpretq_u32_s32(norm);
                n = vpadalq_u16(n, vmull_u8(vget_low_u8(bytes), vget_low_u8(bytes)));
                n = vpadalq_u16(n, vmull_high_u8(bytes, bytes));
                norm = vreinterpretq_s32_u32(n);
                sum = vreinterpretq_s32_u32(vpadalq_u16(vreinterpretq_u32_s32(sum), vpaddlq_u8(bytes)));
            }
            at += 16;
        }
        // Exact: the norm is at most 8192 * 255^2 < 2^31 and the sum's magnitude below 2^21.
        let tail = scalar_correction(&row[full..], signed, sum_factor);
        *c = vaddvq_s32(norm) + sum_factor * vaddvq_s32(sum) + tail;
    }
}

// ---------------------------------------------------------------- the best-two update

/// Updates one group's best-two state (`b1`, `b2`, `i1`) with the dot products `dot` of its 4
/// lanes against db descriptor `index`, correction `c`: score `s = 2 dot - c`; a strictly
/// larger score replaces the best (the lower index keeps a tie).
#[inline]
#[target_feature(enable = "neon")]
fn update_int(b1: &mut int32x4_t, b2: &mut int32x4_t, i1: &mut uint32x4_t, dot: int32x4_t, c: i32, index: u32) {
    let s = vsubq_s32(vaddq_s32(dot, dot), vdupq_n_s32(c));
    let better = vcgtq_s32(s, *b1);
    *b2 = vmaxq_s32(*b2, vminq_s32(*b1, s));
    *b1 = vmaxq_s32(*b1, s);
    *i1 = vbslq_u32(better, vdupq_n_u32(index), *i1);
}

// ---------------------------------------------------------------- Neon (Armv8.0), integer

/// # Safety
/// NEON present; `query.len() >= groups * 4 * quads * 16` (rows of `quads * 16` bytes),
/// `tile.raw_rows.len() >= tile.count * quads * 16`, best slices `>= groups * 4`,
/// `tile.corrections.len() >= tile.count`, indices fit in u32.
#[target_feature(enable = "neon")]
pub(super) unsafe fn neon_int_tile(
    query: &[u8],
    groups: usize,
    quads: usize,
    tile: &IntTile<'_>,
    best: &mut BestInt<'_>,
) {
    let stride = quads * 16;
    let blocks = tile.count.div_ceil(DB_BLOCK_NEON);
    let lines_per_block = tile.prefetch.len().div_ceil(64).div_ceil(blocks.max(1));
    for group in 0..groups {
        let query_rows: [*const u8; 4] = std::array::from_fn(|l| query[(group * 4 + l) * stride..].as_ptr());
        let lane0 = group * 4;
        let (mut b1, mut b2) =
            (vreinterpretq_s32_u32(load4(best.best1, lane0)), vreinterpretq_s32_u32(load4(best.best2, lane0)));
        let mut i1 = load4(best.index1, lane0);
        for block in 0..blocks {
            if group == 0 {
                prefetch_lines(tile.prefetch, block * lines_per_block, lines_per_block);
            }
            let j = block * DB_BLOCK_NEON;
            let width = (tile.count - j).min(DB_BLOCK_NEON);
            // The rows past the tile's end repeat its last row; their results are dropped.
            let rows: [*const u8; DB_BLOCK_NEON] =
                std::array::from_fn(|d| tile.raw_rows[(j + d.min(width - 1)) * stride..].as_ptr());
            let dots = if tile.db_signed {
                // SAFETY: the query rows of `group` and the block's rows hold `quads * 16`
                // bytes each (the caller's bounds); the CPU has NEON.
                unsafe { neon_block::<true>(&query_rows, &rows, quads) }
            } else {
                // SAFETY: as above.
                unsafe { neon_block::<false>(&query_rows, &rows, quads) }
            };
            for (d, dot) in dots.iter().enumerate().take(width) {
                let index = (tile.first_index as usize + j + d) as u32;
                update_int(&mut b1, &mut b2, &mut i1, *dot, tile.corrections[j + d], index);
            }
        }
        store4(best.best1, lane0, vreinterpretq_u32_s32(b1));
        store4(best.best2, lane0, vreinterpretq_u32_s32(b2));
        store4(best.index1, lane0, i1);
    }
}

/// The dot products of 4 query rows with `DB_BLOCK_NEON` db rows: per 16-byte block and row
/// pair two widening multiplies and two pairwise accumulates, then per db row the 4 pair
/// accumulators reduced to one vector of the 4 query lanes.
///
/// # Safety
/// NEON present; every pointer points at `quads * 16` readable bytes.
#[inline]
#[target_feature(enable = "neon")]
unsafe fn neon_block<const SIGNED: bool>(
    query_rows: &[*const u8; 4],
    rows: &[*const u8; DB_BLOCK_NEON],
    quads: usize,
) -> [int32x4_t; DB_BLOCK_NEON] {
    let mut acc = [[vdupq_n_s32(0); DB_BLOCK_NEON]; 4];
    for m in 0..quads {
        let mut q = [vdupq_n_u8(0); 4];
        for l in 0..4 {
            // SAFETY: `m < quads`: the 16 bytes at `m * 16` lie in query row `l`.
            q[l] = unsafe { vld1q_u8(query_rows[l].wrapping_add(m * 16)) };
        }
        let mut b = [vdupq_n_u8(0); DB_BLOCK_NEON];
        for d in 0..DB_BLOCK_NEON {
            // SAFETY: `m < quads`: the 16 bytes at `m * 16` lie in db row `d`.
            b[d] = unsafe { vld1q_u8(rows[d].wrapping_add(m * 16)) };
        }
        for l in 0..4 {
            for d in 0..DB_BLOCK_NEON {
                acc[l][d] = if SIGNED { mac_i8(acc[l][d], q[l], b[d]) } else { mac_u8(acc[l][d], q[l], b[d]) };
            }
        }
    }
    std::array::from_fn(|d| {
        // Lane l of the result is the total of query row l's accumulator.
        let low = vpaddq_s32(acc[0][d], acc[1][d]);
        let high = vpaddq_s32(acc[2][d], acc[3][d]);
        vpaddq_s32(low, high)
    })
}

/// `acc += ` the 16 products `a[i] * b[i]` (u8), pairwise into the 4 lanes (exact: a
/// product is at most `255^2 < 2^16`).
#[inline]
#[target_feature(enable = "neon")]
fn mac_u8(acc: int32x4_t, a: uint8x16_t, b: uint8x16_t) -> int32x4_t {
    let acc = vpadalq_u16(vreinterpretq_u32_s32(acc), vmull_u8(vget_low_u8(a), vget_low_u8(b)));
    vreinterpretq_s32_u32(vpadalq_u16(acc, vmull_high_u8(a, b)))
}

/// `acc += ` the 16 products `a[i] * b[i]` (i8), pairwise into the 4 lanes (exact: a product
/// lies in `[-16256, 16384]`, an i16).
#[inline]
#[target_feature(enable = "neon")]
fn mac_i8(acc: int32x4_t, a: uint8x16_t, b: uint8x16_t) -> int32x4_t {
    let (a, b) = (vreinterpretq_s8_u8(a), vreinterpretq_s8_u8(b));
    let acc = vpadalq_s16(acc, vmull_s8(vget_low_s8(a), vget_low_s8(b)));
    vpadalq_s16(acc, vmull_high_s8(a, b))
}

// ---------------------------------------------------------------- NeonDotprod, integer

/// Query groups per run of the dot-product kernel (register blocking over the query side).
const QUERY_GROUPS_DOT: usize = 4;

/// # Safety
/// NEON + dotprod present; `query.len() >= groups * quads * 64`,
/// `tile.raw_rows.len() >= tile.count * quads * 16`, best slices `>= groups * 4`,
/// `tile.corrections.len() >= tile.count`, indices fit in u32.
#[target_feature(enable = "neon,dotprod")]
pub(super) unsafe fn dotprod_tile(
    query: &[u8],
    groups: usize,
    quads: usize,
    tile: &IntTile<'_>,
    best: &mut BestInt<'_>,
) {
    // Runs of 4 query groups x 4 db rows (16 accumulators + 4 query + 4 db registers); a
    // shorter last run trades query groups for db rows.
    let mut group = 0;
    while group < groups {
        let run = (groups - group).min(QUERY_GROUPS_DOT);
        let prefetch = if group == 0 { tile.prefetch } else { &[] };
        let run_kernel: DotGroups = match (run, tile.db_signed) {
            (4, false) => dot_groups::<4, 4, false>,
            (4, true) => dot_groups::<4, 4, true>,
            (3, false) => dot_groups::<3, 5, false>,
            (3, true) => dot_groups::<3, 5, true>,
            (2, false) => dot_groups::<2, 8, false>,
            (2, true) => dot_groups::<2, 8, true>,
            (_, false) => dot_groups::<1, 12, false>,
            (_, true) => dot_groups::<1, 12, true>,
        };
        // SAFETY: groups `group..group + run` are within `groups` (the caller's bounds), and
        // the CPU has the features (the caller's contract).
        unsafe { run_kernel(query, group, quads, tile, best, prefetch) };
        group += run;
    }
}

/// One monomorphisation of [`dot_groups`] (chosen per run of query groups).
type DotGroups = unsafe fn(&[u8], usize, usize, &IntTile<'_>, &mut BestInt<'_>, &[u8]);

/// `Q` query groups starting at `group` against the whole tile, `D` db rows per block (the
/// last block's missing rows repeat the tile's last row; their results are dropped).
///
/// # Safety
/// As [`dotprod_tile`], with `group + Q <= groups`.
#[inline]
#[target_feature(enable = "neon,dotprod")]
unsafe fn dot_groups<const Q: usize, const D: usize, const SIGNED: bool>(
    query: &[u8],
    group: usize,
    quads: usize,
    tile: &IntTile<'_>,
    best: &mut BestInt<'_>,
    prefetch: &[u8],
) {
    let stride = quads * 16;
    let query_base: [*const u8; Q] = std::array::from_fn(|g| query[(group + g) * quads * 64..].as_ptr());
    let mut b1: [int32x4_t; Q] = std::array::from_fn(|g| vreinterpretq_s32_u32(load4(best.best1, (group + g) * 4)));
    let mut b2: [int32x4_t; Q] = std::array::from_fn(|g| vreinterpretq_s32_u32(load4(best.best2, (group + g) * 4)));
    let mut i1: [uint32x4_t; Q] = std::array::from_fn(|g| load4(best.index1, (group + g) * 4));
    let blocks = tile.count.div_ceil(D);
    let lines_per_block = prefetch.len().div_ceil(64).div_ceil(blocks.max(1));
    for block in 0..blocks {
        prefetch_lines(prefetch, block * lines_per_block, lines_per_block);
        let j = block * D;
        let width = (tile.count - j).min(D);
        let rows: [*const u8; D] = std::array::from_fn(|d| tile.raw_rows[(j + d.min(width - 1)) * stride..].as_ptr());
        // SAFETY: the query groups hold `quads * 64` bytes each and the rows `quads * 16`
        // (the caller's bounds); the CPU has dotprod.
        let acc = unsafe { dot_block::<Q, D, SIGNED>(&query_base, &rows, quads) };
        for g in 0..Q {
            for (d, dot) in acc[g].iter().enumerate().take(width) {
                let index = (tile.first_index as usize + j + d) as u32;
                let dot = vreinterpretq_s32_u32(*dot);
                update_int(&mut b1[g], &mut b2[g], &mut i1[g], dot, tile.corrections[j + d], index);
            }
        }
    }
    for g in 0..Q {
        let lane0 = (group + g) * 4;
        store4(best.best1, lane0, vreinterpretq_u32_s32(b1[g]));
        store4(best.best2, lane0, vreinterpretq_u32_s32(b2[g]));
        store4(best.index1, lane0, i1[g]);
    }
}

/// `Q` query groups x `D` db rows: per 16-byte block of the db rows, 4 chunks of 4 bytes,
/// each one `udot`/`sdot` by element per (group, row).
///
/// # Safety
/// NEON + dotprod present; `query_base[g]` points at `quads * 64` readable bytes, `rows[d]`
/// at `quads * 16`.
#[inline]
#[target_feature(enable = "neon,dotprod")]
unsafe fn dot_block<const Q: usize, const D: usize, const SIGNED: bool>(
    query_base: &[*const u8; Q],
    rows: &[*const u8; D],
    quads: usize,
) -> [[uint32x4_t; D]; Q] {
    let mut acc = [[vdupq_n_u32(0); D]; Q];
    for m in 0..quads {
        let mut b = [vdupq_n_u8(0); D];
        for d in 0..D {
            // SAFETY: `m < quads`: the 16 bytes at `m * 16` lie in row `d`.
            b[d] = unsafe { vld1q_u8(rows[d].wrapping_add(m * 16)) };
        }
        macro_rules! chunk {
            ($lane:literal) => {
                let mut q = [vdupq_n_u8(0); Q];
                for g in 0..Q {
                    // SAFETY: chunk `4 * m + lane < quads * 4`: its 16 bytes lie in the group.
                    q[g] = unsafe { vld1q_u8(query_base[g].wrapping_add((4 * m + $lane) * 16)) };
                }
                for g in 0..Q {
                    for d in 0..D {
                        acc[g][d] = dot_lane::<SIGNED, $lane>(acc[g][d], q[g], b[d]);
                    }
                }
            };
        }
        chunk!(0);
        chunk!(1);
        chunk!(2);
        chunk!(3);
    }
    acc
}

/// `acc[i] += q[4i..4i + 4] . b[4L..4L + 4]`: `udot` (u8) or `sdot` (i8, the lanes then
/// hold i32 bit patterns) by element.
#[inline]
#[target_feature(enable = "neon,dotprod")]
fn dot_lane<const SIGNED: bool, const L: i32>(acc: uint32x4_t, q: uint8x16_t, b: uint8x16_t) -> uint32x4_t {
    let mut acc = acc;
    if SIGNED {
        // SAFETY: one register-only instruction (no memory, stack or flags); the CPU has
        // dotprod (this function's target feature, checked before any kernel runs).
        unsafe {
            asm!(
                "sdot {acc:v}.4s, {q:v}.16b, {b:v}.4b[{lane}]",
                acc = inout(vreg) acc, q = in(vreg) q, b = in(vreg) b, lane = const L,
                options(pure, nomem, nostack, preserves_flags),
            )
        };
    } else {
        // SAFETY: as above.
        unsafe {
            asm!(
                "udot {acc:v}.4s, {q:v}.16b, {b:v}.4b[{lane}]",
                acc = inout(vreg) acc, q = in(vreg) q, b = in(vreg) b, lane = const L,
                options(pure, nomem, nostack, preserves_flags),
            )
        };
    }
    acc
}

// ---------------------------------------------------------------- float matching

/// # Safety
/// NEON present; `query.len() >= groups * dim * 4`, `rows.len() >= count * dim`, best
/// slices `>= groups * 4`, indices fit in u32.
#[target_feature(enable = "neon")]
pub(super) unsafe fn neon_f32_tile(
    query: &[f32],
    groups: usize,
    dim: usize,
    rows: &[f32],
    count: usize,
    first_index: u32,
    best: &mut BestF32<'_>,
) {
    let mut group = 0;
    while group < groups {
        let run = (groups - group).min(4);
        let run_kernel: F32Groups = match run {
            4 => f32_groups::<4, 4>,
            3 => f32_groups::<3, 5>,
            2 => f32_groups::<2, 7>,
            _ => f32_groups::<1, 8>,
        };
        // SAFETY: groups `group..group + run` are within `groups`; the caller's bounds and
        // features.
        unsafe { run_kernel(query, group, dim, rows, count, first_index, best) };
        group += run;
    }
}

/// One monomorphisation of [`f32_groups`].
type F32Groups = unsafe fn(&[f32], usize, usize, &[f32], usize, u32, &mut BestF32<'_>);

/// `Q` query groups (4 lanes each) against all `count` rows, `D` rows per block: per lane
/// `acc = fma(q - d, q - d, acc)` over `k = 0..dim` in order from `+0.0` (the scalar chain),
/// the db value broadcast by `ld1r`.
///
/// # Safety
/// As [`neon_f32_tile`], with `group + Q <= groups`.
#[inline]
#[target_feature(enable = "neon")]
unsafe fn f32_groups<const Q: usize, const D: usize>(
    query: &[f32],
    group: usize,
    dim: usize,
    rows: &[f32],
    count: usize,
    first_index: u32,
    best: &mut BestF32<'_>,
) {
    let q: [*const f32; Q] = std::array::from_fn(|g| query[(group + g) * dim * 4..].as_ptr());
    let mut b1: [float32x4_t; Q] = std::array::from_fn(|g| vreinterpretq_f32_u32(load4(best.best1, (group + g) * 4)));
    let mut b2: [float32x4_t; Q] = std::array::from_fn(|g| vreinterpretq_f32_u32(load4(best.best2, (group + g) * 4)));
    let mut i1: [uint32x4_t; Q] = std::array::from_fn(|g| load4(best.index1, (group + g) * 4));
    let mut j = 0;
    while j < count {
        let block = (count - j).min(D);
        let row: [*const f32; D] = std::array::from_fn(|d| rows[(j + d.min(block - 1)) * dim..].as_ptr());
        let mut acc = [[vdupq_n_f32(0.0); D]; Q];
        for k in 0..dim {
            let mut qk = [vdupq_n_f32(0.0); Q];
            for g in 0..Q {
                // SAFETY: `k < dim`: the 4 f32 at `k * 4` lie in the group's `dim * 4`.
                qk[g] = unsafe { vld1q_f32(q[g].wrapping_add(k * 4)) };
            }
            for d in 0..D {
                // SAFETY: `k < dim` and row `j + min(d, block - 1) < count`.
                let x = unsafe { vld1q_dup_f32(row[d].wrapping_add(k)) };
                for g in 0..Q {
                    let diff = vsubq_f32(qk[g], x);
                    acc[g][d] = vfmaq_f32(acc[g][d], diff, diff);
                }
            }
        }
        for g in 0..Q {
            for (d, dist) in acc[g].iter().enumerate().take(block) {
                let lt1 = vcltq_f32(*dist, b1[g]);
                let lt2 = vcltq_f32(*dist, b2[g]);
                b2[g] = vbslq_f32(lt2, *dist, b2[g]);
                b2[g] = vbslq_f32(lt1, b1[g], b2[g]);
                b1[g] = vbslq_f32(lt1, *dist, b1[g]);
                let index = (first_index as usize + j + d) as u32;
                i1[g] = vbslq_u32(lt1, vdupq_n_u32(index), i1[g]);
            }
        }
        j += block;
    }
    for g in 0..Q {
        let lane0 = (group + g) * 4;
        store4(best.best1, lane0, vreinterpretq_u32_f32(b1[g]));
        store4(best.best2, lane0, vreinterpretq_u32_f32(b2[g]));
        store4(best.index1, lane0, i1[g]);
    }
}

// ---------------------------------------------------------------- retrieval dot products

/// `values[at..at + 4]` as one vector (bounds-checked like [`load4`]).
#[inline]
#[target_feature(enable = "neon")]
fn load_f32x4(values: &[f32], at: usize) -> float32x4_t {
    let lanes = &values[at..at + 4];
    // SAFETY: `lanes` is 4 readable, aligned f32.
    unsafe { vld1q_f32(lanes.as_ptr()) }
}

/// # Safety
/// NEON present; every query at least `dim` long, every `out[q]` of one length `n`,
/// `rows.len() >= n * dim`; little-endian (the `F32` bytes are the native f32).
#[target_feature(enable = "neon")]
pub(super) unsafe fn neon_dot_rows<const Q: usize>(
    queries: [&[f32]; Q],
    rows: &[zerocopy::little_endian::F32],
    dim: usize,
    mut out: [&mut [f32]; Q],
) {
    let full = dim / DOT_LANES;
    let tail = dim - full * DOT_LANES;
    // Missing tail elements count as `fma(0, 0, acc)` in the canonical order.
    let mut query_tails = [[0.0f32; DOT_LANES]; Q];
    for (query_tail, query) in query_tails.iter_mut().zip(queries) {
        query_tail[..tail].copy_from_slice(&query[full * DOT_LANES..dim]);
    }
    let q = queries.map(<[f32]>::as_ptr);
    for i in 0..out.first().map_or(0, |o| o.len()) {
        let row = &rows[i * dim..(i + 1) * dim];
        // `F32` is a transparent 4-byte little-endian float with alignment 1: read as bytes.
        let r = row.as_ptr().cast::<u8>();
        let mut acc = [[vdupq_n_f32(0.0); 4]; Q];
        for c in 0..full {
            for v in 0..4 {
                let at = c * DOT_LANES + v * 4;
                // SAFETY: `at + 4 <= full * 16 <= dim`: 16 bytes inside row `i`.
                let a = vreinterpretq_f32_u8(unsafe { vld1q_u8(r.wrapping_add(at * 4)) });
                for (lanes, q) in acc.iter_mut().zip(q) {
                    // SAFETY: as above, inside the query.
                    let b = unsafe { vld1q_f32(q.wrapping_add(at)) };
                    lanes[v] = vfmaq_f32(lanes[v], a, b);
                }
            }
        }
        if tail != 0 {
            let mut row_tail = [0.0f32; DOT_LANES];
            for (t, x) in row_tail.iter_mut().zip(&row[full * DOT_LANES..]) {
                *t = x.get();
            }
            for (lanes, query_tail) in acc.iter_mut().zip(&query_tails) {
                for (v, lanes) in lanes.iter_mut().enumerate() {
                    *lanes = vfmaq_f32(*lanes, load_f32x4(&row_tail, v * 4), load_f32x4(query_tail, v * 4));
                }
            }
        }
        for (acc, out) in acc.iter().zip(out.iter_mut()) {
            // Lanes `l + (l + 8)`, `l + (l + 4)`, `l + (l + 2)`, `0 + 1`.
            let eight = [vaddq_f32(acc[0], acc[2]), vaddq_f32(acc[1], acc[3])];
            let four = vaddq_f32(eight[0], eight[1]);
            let two = vadd_f32(vget_low_f32(four), vget_high_f32(four));
            out[i] = vget_lane_f32::<0>(two) + vget_lane_f32::<1>(two);
        }
    }
}
