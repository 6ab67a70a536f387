//! SIMD kernels chosen at run time.
//!
//! The matching and retrieval modules are safe Rust; the few loops that need
//! `#[target_feature]` calls and raw loads live here. Every public (crate-visible) entry
//! point is a safe function that (1) checks the CPU really has the kernel's features and
//! (2) checks every slice length the loop relies on, then runs an `unsafe` inner loop that
//! reads only inside those checked bounds.
//!
//! Layouts (set up by `matching`, documented there in full):
//! - integer kinds, AVX-512 VNNI: queries in groups of 16 lanes; for group `g` and 4-byte
//!   chunk `k`, 64 bytes `[lane][4 bytes]` at `(g * chunks + k) * 64`; db rows raw.
//! - integer kinds, AVX2: groups of 8 lanes of i16 pairs, 32 bytes at `(g * pairs + k) * 32`
//!   bytes; db rows widened to i16 (`pairs * 2` values per row). I4 and I2 ([`code_tile`]):
//!   groups of 8 lanes x 4-byte chunks of the int8 query, 32 bytes at `(g * quads + k) * 32`;
//!   db rows as unsigned codes, `quads * 4` bytes per row.
//! - integer kinds, NEON and NEON dot product: rows padded to [`neon_row_bytes`] (see the
//!   `aarch64` module): query rows in groups of 4 (NEON) or groups of 4 lanes x 4-byte
//!   chunks (dot product); db rows padded likewise.
//! - float (F16 widened to f32): groups of `L` lanes (16, 8 or 4), `L` f32 per dimension `k`
//!   at `(g * dim + k) * L`; db rows as f32.
//!
//! Integer kernels track, per query lane, the two largest scores `s = 2 * acc - c_j` (with
//! `c_j` a per-db-descriptor correction, so `dist = |q|^2 - s`) and the index of the largest;
//! float kernels track the two smallest distances. Db descriptors are visited in increasing
//! index and only a strictly better value replaces the best, so ties keep the lower index,
//! exactly as the scalar reference in `matching` does. The AVX-512 VNNI kernel keeps its
//! scores packed with a position in their low bits while it runs ([`packs_best`]), and
//! [`unpack_best`] turns them back into the same best-two state; only the index kept for a
//! tie on the best score may differ, and a tie fails the ratio test, so the matches are
//! the same.

use std::sync::OnceLock;

/// Which implementation of the matching and retrieval kernels runs.
///
/// Each architecture has a chain of kernels from the most portable to the fastest, all
/// starting at [`Kernel::Scalar`]: x86-64 `Scalar < Avx2 < Avx512Vnni`, aarch64
/// `Scalar < Neon < NeonDotprod`. A kernel that the CPU lacks is never run: constructors
/// downgrade it along its chain with [`Kernel::resolve`] (a kernel of another architecture
/// becomes `Scalar`). Every kernel gives the scalar path's results exactly.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Kernel {
    /// Portable Rust, compiles and runs everywhere; the reference for exactness tests.
    Scalar,
    /// x86-64 AVX2 + FMA: `vpmaddwd` on widened i16 for integer descriptors (`vpmaddubsw` on
    /// the codes of I4 and I2), 256-bit FMA for floats.
    Avx2,
    /// x86-64 AVX-512 F/BW/VL + VNNI: `vpdpbusd` (u8 x i8 -> i32) for integer descriptors,
    /// 512-bit FMA for floats.
    Avx512Vnni,
    /// x86-64 AMX-INT8 (Sapphire Rapids and later), with the operating system's permission
    /// for the tile state: `tdpbusd`/`tdpbsud` (16 x 16 x 64 multiply-adds each) for integer
    /// descriptors of `dim % 64 == 0`, the tiles' last `count % 16` rows and everything else
    /// as [`Kernel::Avx512Vnni`].
    Amx,
    /// aarch64 NEON (Armv8.0, every aarch64 core): `umull`/`smull` + `uadalp`/`sadalp` for
    /// integer descriptors, 128-bit FMA (`fmla`) for floats.
    Neon,
    /// aarch64 NEON with the Armv8.2 dot product ("dotprod": Cortex-A55, A75 and later):
    /// `udot`/`sdot` by element for integer descriptors, as [`Kernel::Neon`] for floats.
    NeonDotprod,
}

impl Kernel {
    /// Every kernel: `Scalar`, then each architecture's chain, most portable first.
    pub const ALL: [Kernel; 6] =
        [Kernel::Scalar, Kernel::Avx2, Kernel::Avx512Vnni, Kernel::Amx, Kernel::Neon, Kernel::NeonDotprod];

    /// The fastest kernel this CPU supports, detected once per process. Setting the
    /// environment variable `SEMLOC_FORCE_SCALAR=1` forces [`Kernel::Scalar`];
    /// `SEMLOC_KERNEL=NAME` (a [`Kernel::name`]) caps the choice at that kernel, resolved
    /// down its chain if the CPU lacks it (`SEMLOC_KERNEL=avx512vnni` keeps a process off
    /// AMX, for example when its signal stacks cannot hold the tile state). An unknown name
    /// is ignored.
    pub fn detect() -> Kernel {
        static DETECTED: OnceLock<Kernel> = OnceLock::new();
        *DETECTED.get_or_init(|| {
            if std::env::var_os("SEMLOC_FORCE_SCALAR").is_some_and(|v| v == "1") {
                return Kernel::Scalar;
            }
            let named = std::env::var("SEMLOC_KERNEL").ok();
            if let Some(kernel) = Kernel::ALL.into_iter().find(|k| named.as_deref() == Some(k.name())) {
                return kernel.resolve();
            }
            Kernel::ALL.into_iter().rev().find(|k| k.is_supported()).unwrap_or(Kernel::Scalar)
        })
    }

    /// Whether this CPU can run the kernel (`Scalar` always can).
    pub fn is_supported(self) -> bool {
        match self {
            Kernel::Scalar => true,
            Kernel::Avx2 => has_avx2(),
            Kernel::Avx512Vnni => has_avx512_vnni(),
            Kernel::Amx => has_amx(),
            Kernel::Neon => has_neon(),
            Kernel::NeonDotprod => has_neon_dotprod(),
        }
    }

    /// The next more portable kernel of the same architecture's chain (`None` for `Scalar`).
    fn fallback(self) -> Option<Kernel> {
        match self {
            Kernel::Scalar => None,
            Kernel::Avx2 | Kernel::Neon => Some(Kernel::Scalar),
            Kernel::Avx512Vnni => Some(Kernel::Avx2),
            Kernel::Amx => Some(Kernel::Avx512Vnni),
            Kernel::NeonDotprod => Some(Kernel::Neon),
        }
    }

    /// `self` if supported, else the fastest supported kernel below it in its architecture's
    /// chain (`Scalar` at the end of every chain).
    pub fn resolve(self) -> Kernel {
        let mut kernel = self;
        while !kernel.is_supported() {
            kernel = kernel.fallback().unwrap_or(Kernel::Scalar);
        }
        kernel
    }

    /// All kernels this CPU supports, most portable first (for exactness tests).
    pub fn available() -> impl Iterator<Item = Kernel> {
        Kernel::ALL.into_iter().filter(|k| k.is_supported())
    }

    /// Short lowercase name for reports ("scalar", "avx2", "avx512vnni", "amx", "neon",
    /// "neondotprod").
    pub fn name(self) -> &'static str {
        match self {
            Kernel::Scalar => "scalar",
            Kernel::Avx2 => "avx2",
            Kernel::Avx512Vnni => "avx512vnni",
            Kernel::Amx => "amx",
            Kernel::Neon => "neon",
            Kernel::NeonDotprod => "neondotprod",
        }
    }
}

#[cfg(target_arch = "x86_64")]
fn has_avx2() -> bool {
    std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
}

#[cfg(not(target_arch = "x86_64"))]
fn has_avx2() -> bool {
    false
}

#[cfg(target_arch = "x86_64")]
fn has_avx512_vnni() -> bool {
    has_avx2()
        && std::arch::is_x86_feature_detected!("avx512f")
        && std::arch::is_x86_feature_detected!("avx512bw")
        && std::arch::is_x86_feature_detected!("avx512vl")
        && std::arch::is_x86_feature_detected!("avx512vnni")
}

#[cfg(not(target_arch = "x86_64"))]
fn has_avx512_vnni() -> bool {
    false
}

#[cfg(target_arch = "x86_64")]
fn has_amx() -> bool {
    has_avx512_vnni() && amx::is_available()
}

#[cfg(not(target_arch = "x86_64"))]
fn has_amx() -> bool {
    false
}

#[cfg(target_arch = "x86_64")]
mod amx;
#[cfg(all(target_arch = "x86_64", feature = "tools"))]
pub(crate) use amx::peak_tdpbusd;

// The aarch64 kernels read the map's little-endian floats as native ones: big-endian
// aarch64 runs the scalar path.
#[cfg(all(target_arch = "aarch64", target_endian = "little"))]
fn has_neon() -> bool {
    std::arch::is_aarch64_feature_detected!("neon")
}

#[cfg(not(all(target_arch = "aarch64", target_endian = "little")))]
fn has_neon() -> bool {
    false
}

#[cfg(all(target_arch = "aarch64", target_endian = "little"))]
fn has_neon_dotprod() -> bool {
    has_neon() && std::arch::is_aarch64_feature_detected!("dotprod")
}

#[cfg(not(all(target_arch = "aarch64", target_endian = "little")))]
fn has_neon_dotprod() -> bool {
    false
}

#[cfg(all(target_arch = "aarch64", target_endian = "little"))]
mod aarch64;

/// Bytes per integer descriptor row in the NEON layouts: `dim` rounded up to whole 16-byte
/// vectors (zero padded).
pub(crate) const fn neon_row_bytes(dim: usize) -> usize {
    dim.div_ceil(16) * 16
}

/// Lanes (query descriptors per register) of the integer and float matching kernels.
pub(crate) const fn match_lanes(kernel: Kernel) -> usize {
    match kernel {
        Kernel::Scalar => 1,
        Kernel::Neon | Kernel::NeonDotprod => 4,
        Kernel::Avx2 => 8,
        Kernel::Avx512Vnni | Kernel::Amx => 16,
    }
}

/// Running best-two state of a run of query lanes, shared by all matching kernels.
pub(crate) struct BestInt<'a> {
    /// Largest score per lane (`i32::MIN` = none yet).
    pub best1: &'a mut [i32],
    /// Second-largest score per lane (`i32::MIN` = none yet).
    pub best2: &'a mut [i32],
    /// Db index of `best1`.
    pub index1: &'a mut [u32],
}

/// Running best-two state for float distances (smallest first; `+inf` = none yet).
pub(crate) struct BestF32<'a> {
    pub best1: &'a mut [f32],
    pub best2: &'a mut [f32],
    pub index1: &'a mut [u32],
}

/// One tile of float db descriptors (F16 widened to f32).
#[derive(Clone, Copy)]
pub(crate) struct F32Tile<'a> {
    /// `count * dim` values, row-major.
    pub rows: &'a [f32],
    pub count: usize,
    /// Index of the tile's first descriptor in the image.
    pub first_index: u32,
}

/// One tile of integer db descriptors, as the kernel of `kernel` wants it.
// Each architecture reads only its own kernels' fields (none off x86-64 and aarch64).
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
pub(crate) struct IntTile<'a> {
    /// VNNI: raw rows (`count * dim` bytes). AVX2: rows widened to i16 in `i16_rows`. NEON
    /// and NEON dot product: rows of [`neon_row_bytes`]`(dim)` bytes, zero padded.
    pub raw_rows: &'a [u8],
    pub i16_rows: &'a [i16],
    pub count: usize,
    /// Per-descriptor correction `c_j` (see module docs).
    pub corrections: &'a [i32],
    /// Index of the tile's first descriptor in the image.
    pub first_index: u32,
    /// I8 descriptors: the db side is signed (operands of `vpdpbusd` swap).
    pub db_signed: bool,
    /// `corrections` are packed ([`pack_corrections`]) and `best` holds packed scores: the
    /// AVX-512 VNNI kernel's form when [`packs_best`]; false for every other kernel.
    pub packed: bool,
    /// Bytes the kernel pulls into the L2 cache while it works on this tile (the next tile
    /// or the next image's first one), so that the next tile's first pass does not wait on
    /// memory. A hint only: any slice, possibly empty; never changes a result.
    pub prefetch: &'a [u8],
}

/// The per-row correction `c_j = |b_j|^2 + sum_factor * sum(b_j)` of `out.len()` integer db
/// rows of `dim` elements (`rows` row-major, signed bytes if `signed`), exactly in i32.
///
/// `sum_factor` is `-256` (U8, VNNI), `256` (I8, VNNI) or `0` (AVX2, NEON, scalar), see
/// `matching::MatchScratch`. Every kernel gives the same values (exact integers).
///
/// Panics (programmer error) if `rows` is shorter than `out.len() * dim` or `dim > 8192`.
pub(crate) fn row_corrections(kernel: Kernel, rows: &[u8], dim: usize, signed: bool, sum_factor: i32, out: &mut [i32]) {
    assert!(rows.len() >= out.len() * dim);
    assert!(dim <= 8192, "i32 sums need dim <= 8192");
    assert!(sum_factor.abs() <= 256, "the VNNI flips need |sum_factor| <= 256");
    match kernel.resolve() {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the resolved kernel is supported by this CPU (AVX-512 F/BW/VL/VNNI);
        // `rows` holds `out.len()` rows of `dim` bytes, `|sum_factor| <= 256` (asserted above).
        Kernel::Avx512Vnni | Kernel::Amx => unsafe { x86::avx512_row_corrections(rows, dim, signed, sum_factor, out) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: AVX2 is supported (resolved); lengths asserted above.
        Kernel::Avx2 => unsafe { x86::avx2_row_corrections(rows, dim, signed, sum_factor, out) },
        #[cfg(all(target_arch = "aarch64", target_endian = "little"))]
        // SAFETY: NEON is supported (resolved); the function bounds-checks every load.
        Kernel::Neon | Kernel::NeonDotprod => unsafe {
            aarch64::neon_row_corrections(rows, dim, signed, sum_factor, out)
        },
        _ => {
            for (c, row) in out.iter_mut().zip(rows.chunks_exact(dim.max(1))) {
                *c = scalar_correction(&row[..dim], signed, sum_factor);
            }
        }
    }
}

/// The scalar reference of [`row_corrections`] for one row.
pub(crate) fn scalar_correction(row: &[u8], signed: bool, sum_factor: i32) -> i32 {
    let (norm, sum) = row.iter().fold((0i32, 0i32), |(norm, sum), &b| {
        let v = if signed { i32::from(b as i8) } else { i32::from(b) };
        (norm + v * v, sum + v)
    });
    norm + sum_factor * sum
}

/// Largest descriptor dimension whose packed scores fit i32 (see [`packs_best`]).
pub(crate) const PACKED_MAX_DIM: usize = 512;

/// Bits of a packed score that hold the db row's position (`row mod 16`).
const PACKED_BITS: u32 = 4;

/// Whether `kernel` tracks packed scores at `dim`: `16 s + (15 - row mod 16)` in place of
/// the score `s`, so that the best-two update is a shift, a subtraction and three min/max
/// per db row (the plain one adds a compare, an index broadcast and a mask move), and the
/// best's index follows from one mask move per block of rows (whose rows have distinct
/// `row mod 16`, blocks being at most 16 rows). Packed scores order as scores do, ties broken by
/// position; the two largest packed scores hold the two largest scores. Only AVX-512 VNNI
/// does this (the AMX kernel's tiles share the plain form with its VNNI remainder), up to
/// [`PACKED_MAX_DIM`]: there `|s| <= 3 * 512 * 255^2 < 2^27` and every intermediate
/// (`32 acc`, `16 c_j`) fits i32.
pub(crate) fn packs_best(kernel: Kernel, dim: usize) -> bool {
    kernel == Kernel::Avx512Vnni && dim <= PACKED_MAX_DIM
}

/// Turns the corrections `c_j` of a tile starting at db row `first_index` into the packed
/// kernel's `16 c_j - 15 + (row mod 16)`, so that `32 acc - c'_j = 16 s + (15 - row mod 16)`.
///
/// Panics (programmer error) if a packed correction overflows i32 (`dim` beyond
/// [`PACKED_MAX_DIM`]).
pub(crate) fn pack_corrections(first_index: u32, corrections: &mut [i32]) {
    let lowest = (1 << PACKED_BITS) - 1;
    for (row, c) in (first_index..).zip(corrections.iter_mut()) {
        let position = (row & lowest) as i32;
        *c = c
            .checked_mul(1 << PACKED_BITS)
            .and_then(|c| c.checked_add(position - lowest as i32))
            .expect("packed corrections need dim <= PACKED_MAX_DIM");
    }
}

/// Turns the packed best-two state of `lanes` lanes ([`packs_best`]) back into scores and
/// db indices: `index1` holds the first row of the block where the best last rose, the
/// best's low bits the row's position within it.
pub(crate) fn unpack_best(best: &mut BestInt<'_>, lanes: usize) {
    let lowest = (1u32 << PACKED_BITS) - 1;
    for ((b1, b2), index) in best.best1[..lanes].iter_mut().zip(&mut best.best2[..lanes]).zip(&mut best.index1[..lanes])
    {
        if *b1 != i32::MIN {
            let position = lowest - (*b1 as u32 & lowest);
            *index += position.wrapping_sub(*index) & lowest;
            *b1 >>= PACKED_BITS;
        }
        if *b2 != i32::MIN {
            *b2 >>= PACKED_BITS;
        }
    }
}

/// Updates `best` (lanes `0..groups * lanes`) with one integer db tile.
///
/// `query` is the prepared query of the kernel's layout (`query_bytes` for VNNI and NEON,
/// `query_i16` for AVX2); `dim` is the descriptor length in elements.
///
/// Panics (programmer error) if the kernel is unsupported or a length is inconsistent.
#[allow(clippy::too_many_arguments)]
#[cfg_attr(not(target_arch = "x86_64"), allow(unused_variables))]
pub(crate) fn int_tile(
    kernel: Kernel,
    query_bytes: &[u8],
    query_i16: &[i16],
    groups: usize,
    dim: usize,
    tile: &IntTile<'_>,
    best: &mut BestInt<'_>,
) {
    assert!(kernel.is_supported(), "kernel {kernel:?} not supported by this CPU");
    let lanes = match_lanes(kernel);
    assert!(best.best1.len() >= groups * lanes);
    assert!(best.best2.len() >= groups * lanes);
    assert!(best.index1.len() >= groups * lanes);
    assert!(tile.corrections.len() >= tile.count);
    assert!(u32::try_from(tile.count).is_ok_and(|c| tile.first_index.checked_add(c).is_some()));
    assert!(tile.first_index as usize + tile.count <= i32::MAX as usize);
    assert_eq!(tile.packed, packs_best(kernel, dim), "packed tiles are the VNNI kernel's");
    match kernel {
        Kernel::Scalar => unreachable!("the scalar path does not use int_tile"),
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx512Vnni => {
            assert!(dim.is_multiple_of(4));
            let chunks = dim / 4;
            assert!(query_bytes.len() >= groups * chunks * 64);
            assert!(tile.raw_rows.len() >= tile.count * dim);
            // SAFETY: the CPU has AVX-512 F/BW/VNNI (asserted above) and every slice is at
            // least as long as the loops read (asserted above, see `x86::vnni_tile`).
            unsafe { x86::vnni_tile(query_bytes, groups, chunks, dim, tile, best) }
        }
        #[cfg(target_arch = "x86_64")]
        Kernel::Amx => {
            assert!(dim > 0 && dim.is_multiple_of(64));
            let chunks = dim / 4;
            assert!(query_bytes.len() >= groups * chunks * 64);
            assert!(tile.raw_rows.len() >= tile.count * dim);
            // SAFETY: AMX is available (the kernel is supported: asserted above), so are
            // AVX-512 F/BW (`has_amx` requires them); `dim % 64 == 0` and every slice is at
            // least as long as the kernel reads (asserted above, see `amx::amx_tile`).
            let done = unsafe { amx::amx_tile(query_bytes, groups, dim, tile, best) };
            if done < tile.count {
                let rest = IntTile {
                    raw_rows: &tile.raw_rows[done * dim..],
                    i16_rows: &[],
                    count: tile.count - done,
                    corrections: &tile.corrections[done..],
                    first_index: tile.first_index + done as u32,
                    db_signed: tile.db_signed,
                    packed: false,
                    prefetch: &[],
                };
                // SAFETY: as for `Kernel::Avx512Vnni` (AMX implies its features), on the
                // tile's remaining rows.
                unsafe { x86::vnni_tile(query_bytes, groups, chunks, dim, &rest, best) }
            }
        }
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx2 => {
            let pairs = dim.div_ceil(2);
            assert!(query_i16.len() >= groups * pairs * 16);
            assert!(tile.i16_rows.len() >= tile.count * pairs * 2);
            // SAFETY: the CPU has AVX2 (asserted above); lengths asserted above.
            unsafe { x86::avx2_int_tile(query_i16, groups, pairs, tile, best) }
        }
        #[cfg(all(target_arch = "aarch64", target_endian = "little"))]
        Kernel::Neon | Kernel::NeonDotprod => {
            let quads = neon_row_bytes(dim) / 16;
            assert!(query_bytes.len() >= groups * 4 * quads * 16);
            assert!(tile.raw_rows.len() >= tile.count * quads * 16);
            if kernel == Kernel::NeonDotprod {
                // SAFETY: the CPU has NEON + dotprod (asserted above); lengths asserted above
                // (`groups * quads * 64` query bytes, `quads * 16` bytes per db row).
                unsafe { aarch64::dotprod_tile(query_bytes, groups, quads, tile, best) }
            } else {
                // SAFETY: the CPU has NEON (asserted above); lengths asserted above.
                unsafe { aarch64::neon_int_tile(query_bytes, groups, quads, tile, best) }
            }
        }
        _ => unreachable!("kernel {kernel:?} is not built for this architecture"),
    }
}

/// One tile of I4 or I2 db rows as their small unsigned codes, for [`code_tile`]: the
/// int8 value of code `u` is `(u << shift) - offset` (I4: `u = n + 8`, `16 n = (u << 4) -
/// 128`; I2: `32 (2c - 3) = (c << 6) - 96`), so `q.b = (q.u << shift) - offset * sum(q)`.
/// Multiplying the codes rather than their int8 values lets `vpmaddubsw` (u8 x i8, 32
/// products per instruction) sum several chunks in i16 lanes before widening: half the
/// instructions per multiply-add of `vpmaddwd` on widened values.
#[cfg(target_arch = "x86_64")]
pub(crate) struct CodeTile<'a> {
    /// `count` rows of `quads * 4` code bytes, row-major (bytes past `dim`: any code; the
    /// query is zero there).
    pub codes: &'a [u8],
    pub count: usize,
    /// The largest code (15 for I4, 3 for I2): bounds the i16 sums.
    pub max_code: u8,
    /// `shift` of the code's int8 value.
    pub shift: u32,
    /// Per-descriptor correction `c_j = |b_j|^2` of the int8 values.
    pub corrections: &'a [i32],
    /// Index of the tile's first descriptor in the image.
    pub first_index: u32,
}

/// Updates `best` (lanes `0..groups * 8`) with one tile of codes, on AVX2.
///
/// `query` holds the int8 query in groups of 8 lanes x 4-byte chunks (32 bytes at `(g *
/// quads + k) * 32`, zero past `dim`); `query_offsets` holds `offset * sum(q)` per lane.
/// The scores are those of [`int_tile`] on the codes' int8 values, exactly.
///
/// Panics (programmer error) if the CPU lacks AVX2 or a length is inconsistent.
#[cfg(target_arch = "x86_64")]
pub(crate) fn code_tile(
    query: &[u8],
    query_offsets: &[i32],
    groups: usize,
    quads: usize,
    tile: &CodeTile<'_>,
    best: &mut BestInt<'_>,
) {
    assert!(Kernel::Avx2.is_supported(), "the code kernel needs AVX2");
    let lanes = match_lanes(Kernel::Avx2);
    assert!(query.len() >= groups * quads * 32);
    assert!(query_offsets.len() >= groups * lanes);
    assert!(tile.codes.len() >= tile.count * quads * 4);
    assert!(tile.corrections.len() >= tile.count);
    assert!(best.best1.len() >= groups * lanes);
    assert!(best.best2.len() >= groups * lanes);
    assert!(best.index1.len() >= groups * lanes);
    assert!(tile.first_index as usize + tile.count <= i32::MAX as usize);
    assert!(tile.max_code > 0 && tile.shift <= 8);
    // Each chunk adds at most `2 * max_code * 128` to an i16 lane (|q| <= 128): the lanes
    // are widened to i32 before `flush` chunks could reach `i16::MAX`.
    let flush = (i16::MAX as usize / (2 * 128 * usize::from(tile.max_code))).max(1);
    // `(sum q.u) << shift` must fit in i32 with room for `2 * dot - c_j`: true of I4's and
    // I2's codes up to `MAX_DIM` (8192 x 128 x 15 << 4 < 2^28).
    assert!(((quads * 4) as u64 * 128 * u64::from(tile.max_code)) << tile.shift < 1 << 29);
    // SAFETY: the CPU has AVX2 (asserted above); every length the loops read was asserted
    // above (see `x86::avx2_code_tile`).
    unsafe { x86::avx2_code_tile(query, query_offsets, groups, quads, flush, tile, best) }
}

/// Updates `best` (lanes `0..groups * lanes`) with `count` f32 db rows of `dim` values.
///
/// `query` holds groups of `lanes` f32 per dimension. Each lane accumulates
/// `acc = fma(q - d, q - d, acc)` over `k = 0..dim` in order, starting from `+0.0`, which the
/// scalar reference reproduces bit for bit with `f32::mul_add`.
pub(crate) fn f32_tile(
    kernel: Kernel,
    query: &[f32],
    groups: usize,
    dim: usize,
    tile: &F32Tile<'_>,
    best: &mut BestF32<'_>,
) {
    let F32Tile { rows, count, first_index } = *tile;
    assert!(kernel.is_supported(), "kernel {kernel:?} not supported by this CPU");
    let lanes = match_lanes(kernel);
    assert!(query.len() >= groups * dim * lanes);
    assert!(rows.len() >= count * dim);
    assert!(best.best1.len() >= groups * lanes);
    assert!(best.best2.len() >= groups * lanes);
    assert!(best.index1.len() >= groups * lanes);
    assert!(first_index as usize + count <= i32::MAX as usize);
    match kernel {
        Kernel::Scalar => unreachable!("the scalar path does not use f32_tile"),
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the CPU has the features (asserted above); lengths asserted above.
        Kernel::Avx512Vnni | Kernel::Amx => unsafe {
            x86::avx512_f32_tile(query, groups, dim, rows, count, first_index, best)
        },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the CPU has AVX2 + FMA (asserted above); lengths asserted above.
        Kernel::Avx2 => unsafe { x86::avx2_f32_tile(query, groups, dim, rows, count, first_index, best) },
        #[cfg(all(target_arch = "aarch64", target_endian = "little"))]
        // SAFETY: the CPU has NEON (asserted above); lengths asserted above.
        Kernel::Neon | Kernel::NeonDotprod => unsafe {
            aarch64::neon_f32_tile(query, groups, dim, rows, count, first_index, best)
        },
        _ => unreachable!("kernel {kernel:?} is not built for this architecture"),
    }
}

/// Lane accumulators of the canonical f32 dot product (see [`dot_rows`]).
pub(crate) const DOT_LANES: usize = 16;

/// Dot products of `query` (`dim` values) with `out.len()` consecutive rows of `rows`
/// (little-endian f32, any alignment), in the canonical order shared by all kernels: element
/// `i` goes to lane `i % 16`, each lane accumulates `fma(row[i], query[i], acc)` in increasing
/// `i` from `+0.0` (missing tail elements count as `fma(0, 0, acc)`), then the lanes are
/// summed `l + (l + 8)`, then `l + (l + 4)`, `l + (l + 2)`, `0 + 1`.
pub(crate) fn dot_rows(
    kernel: Kernel,
    query: &[f32],
    rows: &[zerocopy::little_endian::F32],
    dim: usize,
    out: &mut [f32],
) {
    dot_rows_many(kernel, [query], rows, dim, [out]);
}

/// [`dot_rows`] of `Q` queries at once, `out[q][j]` the dot product of `queries[q]` with row
/// `j`: the same bits as `Q` calls, with each row loaded once for all the queries and `Q`
/// independent accumulations in flight (one query's chain of fused multiply-adds is
/// latency-bound). Every `out[q]` has the same length.
pub(crate) fn dot_rows_many<const Q: usize>(
    kernel: Kernel,
    queries: [&[f32]; Q],
    rows: &[zerocopy::little_endian::F32],
    dim: usize,
    out: [&mut [f32]; Q],
) {
    assert!(kernel.is_supported(), "kernel {kernel:?} not supported by this CPU");
    let count = out.first().map_or(0, |o| o.len());
    assert!(queries.iter().all(|q| q.len() >= dim));
    assert!(out.iter().all(|o| o.len() == count));
    assert!(rows.len() >= count * dim);
    match kernel {
        Kernel::Scalar => {
            for (query, out) in queries.iter().zip(out) {
                for (score, row) in out.iter_mut().zip(rows.chunks_exact(dim.max(1))) {
                    *score = dot_scalar(&query[..dim], row);
                }
            }
        }
        #[cfg(target_arch = "x86_64")]
        // SAFETY: AVX-512 F present (asserted above); lengths asserted above; x86-64 is
        // little-endian so the `F32` bytes are native f32.
        Kernel::Avx512Vnni | Kernel::Amx => unsafe { x86::avx512_dot_rows(queries, rows, dim, out) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: AVX2 + FMA present (asserted above); lengths as above.
        Kernel::Avx2 => unsafe { x86::avx2_dot_rows(queries, rows, dim, out) },
        #[cfg(all(target_arch = "aarch64", target_endian = "little"))]
        // SAFETY: NEON present (asserted above); lengths as above; this aarch64 build is
        // little-endian, so the `F32` bytes are native f32.
        Kernel::Neon | Kernel::NeonDotprod => unsafe { aarch64::neon_dot_rows(queries, rows, dim, out) },
        _ => unreachable!("kernel {kernel:?} is not built for this architecture"),
    }
}

/// The scalar reference of the canonical dot product (see [`dot_rows`]).
#[allow(clippy::needless_range_loop)] // lane `l` of the row and of the query, in step
pub(crate) fn dot_scalar(query: &[f32], row: &[zerocopy::little_endian::F32]) -> f32 {
    let mut acc = [0.0f32; DOT_LANES];
    for (q, r) in query.chunks(DOT_LANES).zip(row.chunks(DOT_LANES)) {
        for lane in 0..DOT_LANES {
            let (a, b) = match (r.get(lane), q.get(lane)) {
                (Some(a), Some(b)) => (a.get(), *b),
                _ => (0.0, 0.0),
            };
            acc[lane] = a.mul_add(b, acc[lane]);
        }
    }
    let mut width = DOT_LANES / 2;
    while width > 0 {
        for lane in 0..width {
            acc[lane] += acc[lane + width];
        }
        width /= 2;
    }
    acc[0]
}

/// The int8 codes (as bytes) of `values / scale`, each rounded as
/// [`crate::matching::round_to_code`] rounds (half away from zero, clamped to +-127, NaN
/// to 0): the same bytes on every kernel. `codes.len() == values.len()`.
pub(crate) fn quantise_codes(kernel: Kernel, values: &[f32], scale: f32, codes: &mut [u8]) {
    assert!(kernel.is_supported(), "kernel {kernel:?} not supported by this CPU");
    assert_eq!(values.len(), codes.len());
    match kernel {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: AVX-512 F present (asserted above); equal lengths asserted above.
        Kernel::Avx512Vnni | Kernel::Amx => unsafe { x86::avx512_quantise(values, scale, codes) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: AVX2 present (asserted above); equal lengths asserted above.
        Kernel::Avx2 => unsafe { x86::avx2_quantise(values, scale, codes) },
        _ => {
            for (code, v) in codes.iter_mut().zip(values) {
                *code = crate::matching::round_to_code(v / scale) as u8;
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
// Register tiles index several arrays (accumulators, query groups, db rows) with one
// counter; iterators would hide the tile's shape.
#[allow(clippy::needless_range_loop)]
mod x86 {
    //! The x86-64 kernels. Each `unsafe fn` documents what its caller must guarantee;
    //! the safe wrappers above check it.

    use super::{BestF32, BestInt, CodeTile, DOT_LANES, IntTile};
    use std::arch::x86_64::*;

    /// Query groups processed together (register blocking over the query side); the db
    /// rows per block depend on the run (see [`vnni_tile`]).
    const QUERY_GROUPS: usize = 4;
    const QUERY_GROUPS_AVX2: usize = 2;
    /// Db rows per block of the AVX2 integer kernel: with two query groups, 12 accumulators,
    /// 2 query registers, the broadcast row and the product fill the 16 `ymm` registers
    /// without a spill. Against 4 rows: 5-8 % more multiply-adds per second on the
    /// matching bench's U8 and I8 cases (`cargo bench --bench matching`, docs/PERFORMANCE.md).
    const DB_BLOCK_AVX2_INT: usize = 6;
    /// Db rows per block of the AVX2 code kernel, which also holds the i16 sums of each
    /// accumulator.
    const DB_BLOCK_AVX2_CODES: usize = 4;
    const DB_BLOCK_F32: usize = 6;
    /// Db rows per block of the AVX2 float kernel: one independent FMA chain per row, and 8
    /// chains hide the FMA latency on two FMA pipes (4 did not: 0.45-0.50 of the FMA peak on
    /// the matching bench's F16 case, 0.64-0.70 with 8; docs/PERFORMANCE.md).
    const DB_BLOCK_F32_AVX2: usize = 8;

    // ---------------------------------------------------------------- vector loads and stores

    /// The 32-bit lane types of the best-so-far arrays: any bit pattern is a valid value, so
    /// a vector of lanes can be stored into them.
    pub(super) trait Lane32: Copy {}
    impl Lane32 for i32 {}
    impl Lane32 for u32 {}
    impl Lane32 for f32 {}

    /// `v[at..at + 16]` as one vector. The slice is bounds-checked (once per vector, outside
    /// the inner loops), so the load is the only unsafe operation.
    #[inline]
    #[target_feature(enable = "avx512f")]
    pub(super) fn load512<T: Lane32>(v: &[T], at: usize) -> __m512i {
        let lanes = &v[at..at + 16];
        // SAFETY: `lanes` is 16 readable 32-bit values (64 bytes); the load is unaligned.
        unsafe { _mm512_loadu_si512(lanes.as_ptr().cast()) }
    }

    /// Stores `x` into `v[at..at + 16]` (bounds-checked like [`load512`]).
    #[inline]
    #[target_feature(enable = "avx512f")]
    pub(super) fn store512<T: Lane32>(v: &mut [T], at: usize, x: __m512i) {
        let lanes = &mut v[at..at + 16];
        // SAFETY: `lanes` is 64 writable bytes, exclusively borrowed; every bit pattern is a
        // valid `T` (`Lane32`); the store is unaligned.
        unsafe { _mm512_storeu_si512(lanes.as_mut_ptr().cast(), x) }
    }

    /// `v[at..at + 8]` as one vector (bounds-checked like [`load512`]).
    #[inline]
    #[target_feature(enable = "avx")]
    fn load256<T: Lane32>(v: &[T], at: usize) -> __m256i {
        let lanes = &v[at..at + 8];
        // SAFETY: `lanes` is 8 readable 32-bit values (32 bytes); the load is unaligned.
        unsafe { _mm256_loadu_si256(lanes.as_ptr().cast()) }
    }

    /// Stores `x` into `v[at..at + 8]` (bounds-checked like [`load512`]).
    #[inline]
    #[target_feature(enable = "avx")]
    fn store256<T: Lane32>(v: &mut [T], at: usize, x: __m256i) {
        let lanes = &mut v[at..at + 8];
        // SAFETY: `lanes` is 32 writable bytes, exclusively borrowed; every bit pattern is a
        // valid `T` (`Lane32`); the store is unaligned.
        unsafe { _mm256_storeu_si256(lanes.as_mut_ptr().cast(), x) }
    }

    // ---------------------------------------------------------------- AVX-512 VNNI, integer

    /// # Safety
    /// AVX-512 F/BW/VNNI present; `query.len() >= groups * chunks * 64`,
    /// `tile.raw_rows.len() >= tile.count * dim`, `dim == chunks * 4`, best slices
    /// `>= groups * 16`, `tile.corrections.len() >= tile.count`, indices fit in i32.
    #[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
    pub(super) unsafe fn vnni_tile(
        query: &[u8],
        groups: usize,
        chunks: usize,
        dim: usize,
        tile: &IntTile<'_>,
        best: &mut BestInt<'_>,
    ) {
        // Runs of 4 query groups x 6 db rows (24 accumulators); a shorter last run trades
        // query groups for db rows so that about 24 accumulators stay in flight. Each score
        // form is its own monomorphisation: with both in one body LLVM did not unroll the
        // update, and the accumulators went through a stack array. Plain scores, which only
        // AMX's last rows and dimensions beyond `PACKED_MAX_DIM` use, run one group at a
        // time, which keeps their monomorphisations few.
        let mut group = 0;
        let mut first_run = true;
        while group < groups {
            let run = if tile.packed { (groups - group).min(QUERY_GROUPS) } else { 1 };
            let prefetch = if first_run { tile.prefetch } else { &[] };
            first_run = false;
            let run_kernel: VnniGroups = match (tile.packed, run, tile.db_signed) {
                (true, 4, false) => vnni_groups::<4, 6, false, true>,
                (true, 4, true) => vnni_groups::<4, 6, true, true>,
                (true, 3, false) => vnni_groups::<3, 8, false, true>,
                (true, 3, true) => vnni_groups::<3, 8, true, true>,
                (true, 2, false) => vnni_groups::<2, 12, false, true>,
                (true, 2, true) => vnni_groups::<2, 12, true, true>,
                (true, _, false) => vnni_groups::<1, 16, false, true>,
                (true, _, true) => vnni_groups::<1, 16, true, true>,
                (false, _, false) => vnni_groups::<1, 16, false, false>,
                (false, _, true) => vnni_groups::<1, 16, true, false>,
            };
            // SAFETY: groups `group..group + run` are within `groups` (caller's bounds), and
            // the CPU has the features (the caller's contract).
            unsafe { run_kernel(query, group, chunks, dim, tile, best, prefetch) };
            group += run;
        }
    }

    /// One monomorphisation of [`vnni_groups`] (chosen per run of query groups).
    type VnniGroups = unsafe fn(&[u8], usize, usize, usize, &IntTile<'_>, &mut BestInt<'_>, &[u8]);

    /// Pulls `lines` cache lines of `bytes`, starting at line `from`, into L2 (clamped to
    /// the slice). A hint: no memory is read architecturally.
    #[inline]
    #[target_feature(enable = "avx512f")]
    pub(super) fn prefetch_lines(bytes: &[u8], from: usize, lines: usize) {
        let start = from.saturating_mul(64).min(bytes.len());
        let end = from.saturating_add(lines).saturating_mul(64).min(bytes.len());
        let mut at = start;
        while at < end {
            // `at < bytes.len()`: the address lies inside the slice (prefetches never fault
            // anyway).
            _mm_prefetch::<_MM_HINT_T1>(bytes[at..].as_ptr().cast());
            at += 64;
        }
    }

    /// `Q` query groups starting at `group` against the whole tile, `D` db rows per block;
    /// the last `tile.count % D` rows run as one narrower block.
    ///
    /// # Safety
    /// As [`vnni_tile`], with `group + Q <= groups`, and `PACKED == tile.packed`.
    #[inline]
    #[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
    unsafe fn vnni_groups<const Q: usize, const D: usize, const SIGNED_DB: bool, const PACKED: bool>(
        query: &[u8],
        group: usize,
        chunks: usize,
        dim: usize,
        tile: &IntTile<'_>,
        best: &mut BestInt<'_>,
        prefetch: &[u8],
    ) {
        let query_base: [*const u8; Q] = std::array::from_fn(|g| query[(group + g) * chunks * 64..].as_ptr());
        let blocks = tile.count / D;
        let lines_per_block = prefetch.len().div_ceil(64).div_ceil(blocks.max(1));
        let mut j = 0;
        for block in 0..blocks {
            prefetch_lines(prefetch, block * lines_per_block, lines_per_block);
            // SAFETY: rows `j..j + D` are within `tile.count`; query groups in bounds.
            unsafe { vnni_block::<Q, D, SIGNED_DB, PACKED>(&query_base, group, chunks, dim, j, tile, best) };
            j += D;
        }
        if blocks == 0 {
            prefetch_lines(prefetch, 0, prefetch.len().div_ceil(64));
        }
        macro_rules! tail {
            ($($r:literal)*) => {
                match tile.count - j {
                    0 => {}
                    // SAFETY: rows `j..j + r` are exactly the tile's last rows.
                    $($r => unsafe { vnni_block::<Q, $r, SIGNED_DB, PACKED>(&query_base, group, chunks, dim, j, tile, best) },)*
                    _ => unreachable!("the tail is shorter than D <= 16"),
                }
            };
        }
        tail!(1 2 3 4 5 6 7 8 9 10 11 12 13 14 15);
    }

    /// `Q` query groups x `D` db rows starting at `j`: dot products, then best-two update.
    ///
    /// # Safety
    /// As [`vnni_groups`], with `j + D <= tile.count`; `query_base[g]` points at group
    /// `group + g`'s `chunks * 64` bytes.
    #[inline]
    #[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
    unsafe fn vnni_block<const Q: usize, const D: usize, const SIGNED_DB: bool, const PACKED: bool>(
        query_base: &[*const u8; Q],
        group: usize,
        chunks: usize,
        dim: usize,
        j: usize,
        tile: &IntTile<'_>,
        best: &mut BestInt<'_>,
    ) {
        let rows: [*const u8; D] = std::array::from_fn(|d| tile.raw_rows[(j + d) * dim..].as_ptr());
        let mut acc = [[_mm512_setzero_si512(); D]; Q];
        for k in 0..chunks {
            let mut q = [_mm512_setzero_si512(); Q];
            for g in 0..Q {
                // SAFETY: `k < chunks`, so the 64 bytes at `k * 64` lie in the group's data.
                q[g] = unsafe { _mm512_loadu_si512(query_base[g].wrapping_add(k * 64).cast()) };
            }
            for d in 0..D {
                // SAFETY: `4 * k + 4 <= dim` (dim == 4 * chunks) and row `j + d` is in the tile.
                let word = unsafe { rows[d].wrapping_add(4 * k).cast::<i32>().read_unaligned() };
                let b = _mm512_set1_epi32(word);
                for g in 0..Q {
                    acc[g][d] = if SIGNED_DB {
                        // I8: query (x + 128) as u8, db as i8.
                        _mm512_dpbusd_epi32(acc[g][d], q[g], b)
                    } else {
                        // U8: db as u8, query (x - 128) as i8.
                        _mm512_dpbusd_epi32(acc[g][d], b, q[g])
                    };
                }
            }
        }
        if PACKED {
            // Packed scores (see `packs_best`): 32 acc - c'_j = 16 s + (15 - row mod 16).
            for g in 0..Q {
                let lane0 = (group + g) * 16;
                let (mut b1, mut b2) = (load512(best.best1, lane0), load512(best.best2, lane0));
                for d in 0..D {
                    let c = _mm512_set1_epi32(tile.corrections[j + d]);
                    let s = _mm512_sub_epi32(_mm512_slli_epi32::<{ super::PACKED_BITS + 1 }>(acc[g][d]), c);
                    b2 = _mm512_max_epi32(b2, _mm512_min_epi32(b1, s));
                    b1 = _mm512_max_epi32(b1, s);
                }
                // Against the stored best (not a register kept live through the block).
                let rose = _mm512_cmpneq_epi32_mask(b1, load512(best.best1, lane0));
                let block = _mm512_set1_epi32((tile.first_index as usize + j) as i32);
                let i1 = _mm512_mask_mov_epi32(load512(best.index1, lane0), rose, block);
                store512(best.best1, lane0, b1);
                store512(best.best2, lane0, b2);
                store512(best.index1, lane0, i1);
            }
            return;
        }
        for g in 0..Q {
            let lane0 = (group + g) * 16;
            let (mut b1, mut b2) = (load512(best.best1, lane0), load512(best.best2, lane0));
            let mut i1 = load512(best.index1, lane0);
            for d in 0..D {
                let c = _mm512_set1_epi32(tile.corrections[j + d]);
                let s = _mm512_sub_epi32(_mm512_add_epi32(acc[g][d], acc[g][d]), c);
                let better = _mm512_cmpgt_epi32_mask(s, b1);
                b2 = _mm512_max_epi32(b2, _mm512_min_epi32(b1, s));
                b1 = _mm512_max_epi32(b1, s);
                let index = (tile.first_index as usize + j + d) as i32;
                i1 = _mm512_mask_mov_epi32(i1, better, _mm512_set1_epi32(index));
            }
            store512(best.best1, lane0, b1);
            store512(best.best2, lane0, b2);
            store512(best.index1, lane0, i1);
        }
    }

    /// # Safety
    /// AVX-512 F/BW/VL/VNNI present; `rows.len() >= out.len() * dim`, `dim <= 8192`,
    /// `|sum_factor| <= 256`.
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512vnni")]
    pub(super) unsafe fn avx512_row_corrections(
        rows: &[u8],
        dim: usize,
        signed: bool,
        sum_factor: i32,
        out: &mut [i32],
    ) {
        // c = |b|^2 + f sum(b) = sum b (b + f): one product per element. Each `b + f` fits
        // i16 (|f| <= 256), each product and every row's sum fit i32 (dim <= 8192).
        let factor = _mm512_set1_epi16(sum_factor as i16);
        // Sixteen rows at a time, their lanes summed together (`sum_lanes_of_16`): a
        // horizontal reduction per row took about half the instructions of a 128-dimension
        // row's products. A last group of fewer rows sums zeros in the others' place and
        // stores only its own.
        for (group_index, group) in out.chunks_mut(16).enumerate() {
            let first = group_index * 16;
            let mut partial = [_mm512_setzero_si512(); 16];
            for (r, acc) in partial.iter_mut().take(group.len()).enumerate() {
                let row = &rows[(first + r) * dim..(first + r + 1) * dim];
                let mut at = 0;
                while at < dim {
                    let n = (dim - at).min(32);
                    let mask: __mmask32 = if n == 32 { u32::MAX } else { (1u32 << n) - 1 };
                    // SAFETY: only the `n` unmasked bytes `at..at + n <= dim` of the row are
                    // read; masked-off bytes do not fault.
                    let bytes = unsafe { _mm256_maskz_loadu_epi8(mask, row[at..].as_ptr().cast()) };
                    let wide = if signed { _mm512_cvtepi8_epi16(bytes) } else { _mm512_cvtepu8_epi16(bytes) };
                    // Masked-off elements are zero in `wide`: their products are zero.
                    *acc = _mm512_dpwssd_epi32(*acc, wide, _mm512_add_epi16(wide, factor));
                    at += 32;
                }
            }
            let sums = sum_lanes_of_16(partial);
            let lanes: __mmask16 = if group.len() == 16 { u16::MAX } else { (1u16 << group.len()) - 1 };
            // SAFETY: only the `group.len()` unmasked lanes are written, all within `group`;
            // masked-off lanes do not fault.
            unsafe { _mm512_mask_storeu_epi32(group.as_mut_ptr().cast(), lanes, sums) };
        }
    }

    /// Lane `r` of the result is the sum of the 16 lanes of `v[r]` (exact, wrapping i32),
    /// in 45 instructions for the 16 vectors where 16 separate reductions take about 150:
    /// pairs of vectors are interleaved and added, halving the lanes each holds per vector
    /// at every level.
    #[target_feature(enable = "avx512f")]
    fn sum_lanes_of_16(v: [__m512i; 16]) -> __m512i {
        // Per 128-bit block, rows a, b: [a0 + a2, b0 + b2, a1 + a3, b1 + b3].
        let pairs: [__m512i; 8] = core::array::from_fn(|k| {
            let (a, b) = (v[2 * k], v[2 * k + 1]);
            _mm512_add_epi32(_mm512_unpacklo_epi32(a, b), _mm512_unpackhi_epi32(a, b))
        });
        // Per 128-bit block, the block's sums of rows 4k .. 4k + 3.
        let quads: [__m512i; 4] = core::array::from_fn(|k| {
            let (a, b) = (pairs[2 * k], pairs[2 * k + 1]);
            _mm512_add_epi32(_mm512_unpacklo_epi64(a, b), _mm512_unpackhi_epi64(a, b))
        });
        // Blocks (a0 + a1, a2 + a3, b0 + b1, b2 + b3) of two vectors a, b.
        let fold = |a: __m512i, b: __m512i| {
            _mm512_add_epi32(_mm512_shuffle_i32x4::<0b10_00_10_00>(a, b), _mm512_shuffle_i32x4::<0b11_01_11_01>(a, b))
        };
        fold(fold(quads[0], quads[1]), fold(quads[2], quads[3]))
    }

    /// # Safety
    /// AVX2 present; `rows.len() >= out.len() * dim`, `dim <= 8192`.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn avx2_row_corrections(rows: &[u8], dim: usize, signed: bool, sum_factor: i32, out: &mut [i32]) {
        let ones = _mm256_set1_epi16(1);
        let full = dim / 16 * 16;
        for (i, c) in out.iter_mut().enumerate() {
            let row = &rows[i * dim..(i + 1) * dim];
            let mut norm = _mm256_setzero_si256();
            let mut sum = _mm256_setzero_si256();
            let mut at = 0;
            while at < full {
                // SAFETY: `at + 16 <= full <= dim`: 16 bytes inside the row.
                let bytes = unsafe { _mm_loadu_si128(row[at..].as_ptr().cast()) };
                let wide = if signed { _mm256_cvtepi8_epi16(bytes) } else { _mm256_cvtepu8_epi16(bytes) };
                norm = _mm256_add_epi32(norm, _mm256_madd_epi16(wide, wide));
                sum = _mm256_add_epi32(sum, _mm256_madd_epi16(wide, ones));
                at += 16;
            }
            let mut lanes = [0i32; 8];
            let mut sums = [0i32; 8];
            store256(&mut lanes, 0, norm);
            store256(&mut sums, 0, sum);
            let tail = super::scalar_correction(&row[full..], signed, sum_factor);
            *c = lanes.iter().sum::<i32>() + sum_factor * sums.iter().sum::<i32>() + tail;
        }
    }

    // ---------------------------------------------------------------- AVX2, integer

    /// # Safety
    /// AVX2 present; `query.len() >= groups * pairs * 16`,
    /// `tile.i16_rows.len() >= tile.count * pairs * 2`, best slices `>= groups * 8`,
    /// corrections `>= tile.count`, indices fit in i32.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn avx2_int_tile(
        query: &[i16],
        groups: usize,
        pairs: usize,
        tile: &IntTile<'_>,
        best: &mut BestInt<'_>,
    ) {
        let mut group = 0;
        while group < groups {
            let run = (groups - group).min(QUERY_GROUPS_AVX2);
            if run == QUERY_GROUPS_AVX2 {
                // SAFETY: groups `group..group + run` are within `groups`; the CPU has AVX2.
                unsafe { avx2_int_groups::<QUERY_GROUPS_AVX2>(query, group, pairs, tile, best) };
            } else {
                for g in group..group + run {
                    // SAFETY: group `g` is within `groups`; the CPU has AVX2.
                    unsafe { avx2_int_groups::<1>(query, g, pairs, tile, best) };
                }
            }
            group += run;
        }
    }

    /// # Safety
    /// As [`avx2_int_tile`], with `group + Q <= groups`.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn avx2_int_groups<const Q: usize>(
        query: &[i16],
        group: usize,
        pairs: usize,
        tile: &IntTile<'_>,
        best: &mut BestInt<'_>,
    ) {
        let query_base: [*const i16; Q] = std::array::from_fn(|g| query[(group + g) * pairs * 16..].as_ptr());
        let mut j = 0;
        while j + DB_BLOCK_AVX2_INT <= tile.count {
            // SAFETY: rows `j..j + DB_BLOCK_AVX2_INT` are in the tile.
            unsafe { avx2_int_block::<Q, DB_BLOCK_AVX2_INT>(&query_base, group, pairs, j, tile, best) };
            j += DB_BLOCK_AVX2_INT;
        }
        while j < tile.count {
            // SAFETY: row `j` is in the tile.
            unsafe { avx2_int_block::<Q, 1>(&query_base, group, pairs, j, tile, best) };
            j += 1;
        }
    }

    /// # Safety
    /// As [`avx2_int_groups`], with `j + D <= tile.count`.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn avx2_int_block<const Q: usize, const D: usize>(
        query_base: &[*const i16; Q],
        group: usize,
        pairs: usize,
        j: usize,
        tile: &IntTile<'_>,
        best: &mut BestInt<'_>,
    ) {
        let rows: [*const i16; D] = std::array::from_fn(|d| tile.i16_rows[(j + d) * pairs * 2..].as_ptr());
        let mut acc = [[_mm256_setzero_si256(); D]; Q];
        for k in 0..pairs {
            let mut q = [_mm256_setzero_si256(); Q];
            for g in 0..Q {
                // SAFETY: `k < pairs`: 16 i16 at `k * 16` lie in the group's `pairs * 16`.
                q[g] = unsafe { _mm256_loadu_si256(query_base[g].wrapping_add(k * 16).cast()) };
            }
            for d in 0..D {
                // SAFETY: `2 * k + 2 <= pairs * 2`: the pair lies in row `j + d`.
                let word = unsafe { rows[d].wrapping_add(2 * k).cast::<i32>().read_unaligned() };
                let b = _mm256_set1_epi32(word);
                for g in 0..Q {
                    acc[g][d] = _mm256_add_epi32(acc[g][d], _mm256_madd_epi16(q[g], b));
                }
            }
        }
        avx2_update_best::<Q, D>(&acc, group, j, tile.corrections, tile.first_index, best);
    }

    /// Folds the scores `s = 2 * dot - c_j` of db rows `j..j + D` (their dot products with
    /// query groups `group..group + Q` in `dots`) into those groups' best two, in row order.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn avx2_update_best<const Q: usize, const D: usize>(
        dots: &[[__m256i; D]; Q],
        group: usize,
        j: usize,
        corrections: &[i32],
        first_index: u32,
        best: &mut BestInt<'_>,
    ) {
        for g in 0..Q {
            let lane0 = (group + g) * 8;
            let (mut b1, mut b2) = (load256(best.best1, lane0), load256(best.best2, lane0));
            let mut i1 = load256(best.index1, lane0);
            for d in 0..D {
                let c = _mm256_set1_epi32(corrections[j + d]);
                let s = _mm256_sub_epi32(_mm256_add_epi32(dots[g][d], dots[g][d]), c);
                let better = _mm256_cmpgt_epi32(s, b1);
                b2 = _mm256_max_epi32(b2, _mm256_min_epi32(b1, s));
                b1 = _mm256_max_epi32(b1, s);
                let index = (first_index as usize + j + d) as i32;
                i1 = _mm256_blendv_epi8(i1, _mm256_set1_epi32(index), better);
            }
            store256(best.best1, lane0, b1);
            store256(best.best2, lane0, b2);
            store256(best.index1, lane0, i1);
        }
    }

    // ---------------------------------------------------------------- AVX2, I4 and I2 codes

    /// # Safety
    /// AVX2 present; `query.len() >= groups * quads * 32`, `query_offsets.len() >= groups *
    /// 8`, `tile.codes.len() >= tile.count * quads * 4`, best slices `>= groups * 8`,
    /// corrections `>= tile.count`, indices fit in i32; `flush` chunks of codes up to
    /// `tile.max_code` against int8 queries fit in i16 lanes, and the i32 sums do not
    /// overflow (see `super::code_tile`).
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn avx2_code_tile(
        query: &[u8],
        query_offsets: &[i32],
        groups: usize,
        quads: usize,
        flush: usize,
        tile: &CodeTile<'_>,
        best: &mut BestInt<'_>,
    ) {
        let mut group = 0;
        while group < groups {
            let run = (groups - group).min(QUERY_GROUPS_AVX2);
            if run == QUERY_GROUPS_AVX2 {
                // SAFETY: groups `group..group + run` are within `groups`; the CPU has AVX2.
                unsafe { avx2_code_groups::<QUERY_GROUPS_AVX2>(query, query_offsets, group, quads, flush, tile, best) };
            } else {
                for g in group..group + run {
                    // SAFETY: group `g` is within `groups`; the CPU has AVX2.
                    unsafe { avx2_code_groups::<1>(query, query_offsets, g, quads, flush, tile, best) };
                }
            }
            group += run;
        }
    }

    /// # Safety
    /// As [`avx2_code_tile`], with `group + Q <= groups`.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn avx2_code_groups<const Q: usize>(
        query: &[u8],
        query_offsets: &[i32],
        group: usize,
        quads: usize,
        flush: usize,
        tile: &CodeTile<'_>,
        best: &mut BestInt<'_>,
    ) {
        let query_base: [*const u8; Q] = std::array::from_fn(|g| query[(group + g) * quads * 32..].as_ptr());
        let offsets: [__m256i; Q] = std::array::from_fn(|g| load256(query_offsets, (group + g) * 8));
        let mut j = 0;
        while j + DB_BLOCK_AVX2_CODES <= tile.count {
            // SAFETY: rows `j..j + DB_BLOCK_AVX2_CODES` are in the tile.
            unsafe {
                avx2_code_block::<Q, DB_BLOCK_AVX2_CODES>(&query_base, &offsets, group, quads, flush, j, tile, best)
            };
            j += DB_BLOCK_AVX2_CODES;
        }
        while j < tile.count {
            // SAFETY: row `j` is in the tile.
            unsafe { avx2_code_block::<Q, 1>(&query_base, &offsets, group, quads, flush, j, tile, best) };
            j += 1;
        }
    }

    /// # Safety
    /// As [`avx2_code_groups`], with `j + D <= tile.count`.
    #[inline]
    #[allow(clippy::too_many_arguments)]
    #[target_feature(enable = "avx2")]
    unsafe fn avx2_code_block<const Q: usize, const D: usize>(
        query_base: &[*const u8; Q],
        offsets: &[__m256i; Q],
        group: usize,
        quads: usize,
        flush: usize,
        j: usize,
        tile: &CodeTile<'_>,
        best: &mut BestInt<'_>,
    ) {
        let rows: [*const u8; D] = std::array::from_fn(|d| tile.codes[(j + d) * quads * 4..].as_ptr());
        let ones = _mm256_set1_epi16(1);
        let mut acc = [[_mm256_setzero_si256(); D]; Q];
        let mut k = 0;
        while k < quads {
            // Up to `flush` chunks summed in i16 lanes, then widened into `acc`.
            let end = (k + flush).min(quads);
            let mut sums = [[_mm256_setzero_si256(); D]; Q];
            while k < end {
                let mut q = [_mm256_setzero_si256(); Q];
                for g in 0..Q {
                    // SAFETY: `k < quads`: 32 bytes at `k * 32` lie in the group's `quads * 32`.
                    q[g] = unsafe { _mm256_loadu_si256(query_base[g].wrapping_add(k * 32).cast()) };
                }
                for d in 0..D {
                    // SAFETY: `4 * k + 4 <= quads * 4`: the chunk lies in row `j + d`.
                    let word = unsafe { rows[d].wrapping_add(4 * k).cast::<i32>().read_unaligned() };
                    let b = _mm256_set1_epi32(word);
                    for g in 0..Q {
                        // Codes (unsigned) times the query (signed), pairs summed in i16.
                        sums[g][d] = _mm256_add_epi16(sums[g][d], _mm256_maddubs_epi16(b, q[g]));
                    }
                }
                k += 1;
            }
            for g in 0..Q {
                for d in 0..D {
                    acc[g][d] = _mm256_add_epi32(acc[g][d], _mm256_madd_epi16(sums[g][d], ones));
                }
            }
        }
        // q.b = (q.u << shift) - offset * sum(q).
        let shift = _mm_cvtsi32_si128(tile.shift as i32);
        for g in 0..Q {
            for d in 0..D {
                acc[g][d] = _mm256_sub_epi32(_mm256_sll_epi32(acc[g][d], shift), offsets[g]);
            }
        }
        avx2_update_best::<Q, D>(&acc, group, j, tile.corrections, tile.first_index, best);
    }

    // ---------------------------------------------------------------- float matching

    /// # Safety
    /// AVX-512 F present; `query.len() >= groups * dim * 16`, `rows.len() >= count * dim`,
    /// best slices `>= groups * 16`, indices fit in i32.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn avx512_f32_tile(
        query: &[f32],
        groups: usize,
        dim: usize,
        rows: &[f32],
        count: usize,
        first_index: u32,
        best: &mut BestF32<'_>,
    ) {
        for group in 0..groups {
            let q = query[group * dim * 16..].as_ptr();
            let lane0 = group * 16;
            let mut b1 = _mm512_castsi512_ps(load512(best.best1, lane0));
            let mut b2 = _mm512_castsi512_ps(load512(best.best2, lane0));
            let mut i1 = load512(best.index1, lane0);
            let mut j = 0;
            while j < count {
                let block = (count - j).min(DB_BLOCK_F32);
                let mut acc = [_mm512_setzero_ps(); DB_BLOCK_F32];
                let row: [*const f32; DB_BLOCK_F32] =
                    std::array::from_fn(|d| rows[(j + d.min(block - 1)) * dim..].as_ptr());
                for k in 0..dim {
                    // SAFETY: `k < dim`: 16 f32 at `k * 16` lie in the group's `dim * 16`.
                    let qk = unsafe { _mm512_loadu_ps(q.wrapping_add(k * 16)) };
                    for d in 0..DB_BLOCK_F32 {
                        // SAFETY: `k < dim` and row `j + min(d, block - 1) < count`.
                        let x = unsafe { *row[d].wrapping_add(k) };
                        let diff = _mm512_sub_ps(qk, _mm512_set1_ps(x));
                        acc[d] = _mm512_fmadd_ps(diff, diff, acc[d]);
                    }
                }
                for (d, dist) in acc.iter().enumerate().take(block) {
                    let lt1 = _mm512_cmp_ps_mask::<_CMP_LT_OQ>(*dist, b1);
                    let lt2 = _mm512_cmp_ps_mask::<_CMP_LT_OQ>(*dist, b2);
                    b2 = _mm512_mask_mov_ps(b2, lt2, *dist);
                    b2 = _mm512_mask_mov_ps(b2, lt1, b1);
                    b1 = _mm512_mask_mov_ps(b1, lt1, *dist);
                    let index = (first_index as usize + j + d) as i32;
                    i1 = _mm512_mask_mov_epi32(i1, lt1, _mm512_set1_epi32(index));
                }
                j += block;
            }
            store512(best.best1, lane0, _mm512_castps_si512(b1));
            store512(best.best2, lane0, _mm512_castps_si512(b2));
            store512(best.index1, lane0, i1);
        }
    }

    /// # Safety
    /// AVX2 + FMA present; `query.len() >= groups * dim * 8`, `rows.len() >= count * dim`,
    /// best slices `>= groups * 8`, indices fit in i32.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn avx2_f32_tile(
        query: &[f32],
        groups: usize,
        dim: usize,
        rows: &[f32],
        count: usize,
        first_index: u32,
        best: &mut BestF32<'_>,
    ) {
        for group in 0..groups {
            let q = query[group * dim * 8..].as_ptr();
            let lane0 = group * 8;
            let mut b1 = _mm256_castsi256_ps(load256(best.best1, lane0));
            let mut b2 = _mm256_castsi256_ps(load256(best.best2, lane0));
            let mut i1 = load256(best.index1, lane0);
            let mut j = 0;
            while j < count {
                let block = (count - j).min(DB_BLOCK_F32_AVX2);
                let mut acc = [_mm256_setzero_ps(); DB_BLOCK_F32_AVX2];
                let row: [*const f32; DB_BLOCK_F32_AVX2] =
                    std::array::from_fn(|d| rows[(j + d.min(block - 1)) * dim..].as_ptr());
                for k in 0..dim {
                    // SAFETY: `k < dim`: 8 f32 at `k * 8` lie in the group's `dim * 8`.
                    let qk = unsafe { _mm256_loadu_ps(q.wrapping_add(k * 8)) };
                    for d in 0..DB_BLOCK_F32_AVX2 {
                        // SAFETY: `k < dim` and row `j + min(d, block - 1) < count`.
                        let x = unsafe { *row[d].wrapping_add(k) };
                        let diff = _mm256_sub_ps(qk, _mm256_set1_ps(x));
                        acc[d] = _mm256_fmadd_ps(diff, diff, acc[d]);
                    }
                }
                for (d, dist) in acc.iter().enumerate().take(block) {
                    let lt1 = _mm256_cmp_ps::<_CMP_LT_OQ>(*dist, b1);
                    let lt2 = _mm256_cmp_ps::<_CMP_LT_OQ>(*dist, b2);
                    b2 = _mm256_blendv_ps(b2, *dist, lt2);
                    b2 = _mm256_blendv_ps(b2, b1, lt1);
                    b1 = _mm256_blendv_ps(b1, *dist, lt1);
                    let index = (first_index as usize + j + d) as i32;
                    i1 = _mm256_blendv_epi8(i1, _mm256_set1_epi32(index), _mm256_castps_si256(lt1));
                }
                j += block;
            }
            store256(best.best1, lane0, _mm256_castps_si256(b1));
            store256(best.best2, lane0, _mm256_castps_si256(b2));
            store256(best.index1, lane0, i1);
        }
    }

    // ---------------------------------------------------------------- retrieval dot products

    /// # Safety
    /// AVX-512 F present; every query at least `dim` long, every `out[q]` of one length
    /// `n`, `rows.len() >= n * dim`.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn avx512_dot_rows<const Q: usize>(
        queries: [&[f32]; Q],
        rows: &[zerocopy::little_endian::F32],
        dim: usize,
        mut out: [&mut [f32]; Q],
    ) {
        let n = out.first().map_or(0, |o| o.len());
        // Sixteen dot products at a time (`Q` queries x `16 / Q` rows): sixteen independent
        // chains of FMAs keep both FMA units busy where one query's chain waits on its own
        // latency, and their sixteen reductions share one transposed tree.
        let block = if Q > 0 && DOT_LANES.is_multiple_of(Q) { DOT_LANES / Q } else { 0 };
        let mut first = 0;
        if block > 0 {
            while first + block <= n {
                // SAFETY: rows `first..first + block` are below `n`; the caller's bounds.
                unsafe { avx512_dot_block(&queries, rows, dim, first, block, &mut out) };
                first += block;
            }
        }
        let full = dim / DOT_LANES;
        let tail = dim % DOT_LANES;
        let tail_mask: __mmask16 = ((1u32 << tail) - 1) as __mmask16;
        let q = queries.map(<[f32]>::as_ptr);
        for i in first..n {
            // `F32` is a transparent 4-byte little-endian float: on x86-64 its bytes are
            // the native f32.
            let r = rows[i * dim..].as_ptr().cast::<f32>();
            let mut acc = [_mm512_setzero_ps(); Q];
            for c in 0..full {
                // SAFETY: `c * 16 + 16 <= dim`: inside row `i`.
                let a = unsafe { _mm512_loadu_ps(r.wrapping_add(c * 16)) };
                for (acc, q) in acc.iter_mut().zip(q) {
                    // SAFETY: `c * 16 + 16 <= dim`: inside the query.
                    let b = unsafe { _mm512_loadu_ps(q.wrapping_add(c * 16)) };
                    *acc = _mm512_fmadd_ps(a, b, *acc);
                }
            }
            if tail != 0 {
                // SAFETY: masked-off lanes are not read (no fault); the unmasked ones are
                // `full * 16 + l < dim`, inside row `i`.
                let a = unsafe { _mm512_maskz_loadu_ps(tail_mask, r.wrapping_add(full * 16)) };
                for (acc, q) in acc.iter_mut().zip(q) {
                    // SAFETY: as above, inside the query.
                    let b = unsafe { _mm512_maskz_loadu_ps(tail_mask, q.wrapping_add(full * 16)) };
                    *acc = _mm512_fmadd_ps(a, b, *acc);
                }
            }
            for (acc, out) in acc.iter().zip(out.iter_mut()) {
                let half = _mm256_add_ps(
                    _mm512_castps512_ps256(*acc),
                    _mm256_castpd_ps(_mm512_extractf64x4_pd::<1>(_mm512_castps_pd(*acc))),
                );
                out[i] = reduce8(half);
            }
        }
    }

    /// Rows `first..first + block` of [`avx512_dot_rows`] for every query, `Q * block == 16`:
    /// accumulator `q * block + r` holds query `q` with row `first + r`, each lane in the
    /// canonical order, and [`reduce16`] sums all sixteen with the canonical tree.
    ///
    /// # Safety
    /// As [`avx512_dot_rows`], and `first + block <= out[q].len()`.
    #[inline]
    #[target_feature(enable = "avx512f")]
    unsafe fn avx512_dot_block<const Q: usize>(
        queries: &[&[f32]; Q],
        rows: &[zerocopy::little_endian::F32],
        dim: usize,
        first: usize,
        block: usize,
        out: &mut [&mut [f32]; Q],
    ) {
        let full = dim / DOT_LANES;
        let tail = dim % DOT_LANES;
        let tail_mask: __mmask16 = ((1u32 << tail) - 1) as __mmask16;
        let q = queries.map(<[f32]>::as_ptr);
        let r = rows[first * dim..].as_ptr().cast::<f32>();
        let mut acc = [_mm512_setzero_ps(); DOT_LANES];
        let mut chunk = |offset: usize, mask: __mmask16| {
            let mut b = [_mm512_setzero_ps(); Q];
            for (b, q) in b.iter_mut().zip(q) {
                // SAFETY: lanes `offset + l < dim` of the query (the mask drops the rest,
                // which are neither read nor faulted on).
                *b = unsafe { _mm512_maskz_loadu_ps(mask, q.wrapping_add(offset)) };
            }
            for row in 0..block {
                // SAFETY: as above, inside row `first + row < n` (`rows.len() >= n * dim`).
                let a = unsafe { _mm512_maskz_loadu_ps(mask, r.wrapping_add(row * dim + offset)) };
                for (k, b) in b.iter().enumerate() {
                    acc[k * block + row] = _mm512_fmadd_ps(a, *b, acc[k * block + row]);
                }
            }
        };
        for c in 0..full {
            chunk(c * DOT_LANES, !0);
        }
        if tail != 0 {
            // Masked-off lanes load 0: the canonical `fma(0, 0, acc)` past `dim`.
            chunk(full * DOT_LANES, tail_mask);
        }
        let reduced = reduce16(&acc);
        let mut sums = [0.0f32; DOT_LANES];
        // SAFETY: `sums` holds 16 f32.
        unsafe { _mm512_storeu_ps(sums.as_mut_ptr(), reduced) };
        for (k, out) in out.iter_mut().enumerate() {
            for row in 0..block {
                out[first + row] = sums[reduced_lane(k * block + row)];
            }
        }
    }

    /// The lane of [`reduce16`]'s result that holds accumulator `v`'s sum.
    #[inline]
    const fn reduced_lane(v: usize) -> usize {
        4 * (v % 4) + v / 4
    }

    /// The canonical reductions of sixteen accumulators at once: each is summed lanes
    /// `l + (l + 8)`, `l + (l + 4)`, `l + (l + 2)`, `0 + 1`, the same additions of the same
    /// values as [`reduce8`] after the first step (so the same bits), with each step's
    /// shuffles serving two accumulators. Accumulator `v`'s sum is in lane
    /// [`reduced_lane`]`(v)`.
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn reduce16(v: &[__m512; DOT_LANES]) -> __m512 {
        // Halves of 256 bits: [a lo | b lo] + [a hi | b hi] -> a's 8 sums, then b's.
        let eights: [__m512; 8] = std::array::from_fn(|j| {
            let (a, b) = (v[2 * j], v[2 * j + 1]);
            _mm512_add_ps(_mm512_shuffle_f32x4::<0x44>(a, b), _mm512_shuffle_f32x4::<0xEE>(a, b))
        });
        // Quarters: each 128-bit block becomes one accumulator's 4 sums, in the order
        // v[4j], v[4j + 1], v[4j + 2], v[4j + 3].
        let fours: [__m512; 4] = std::array::from_fn(|j| {
            let (t, s) = (eights[2 * j], eights[2 * j + 1]);
            _mm512_add_ps(_mm512_shuffle_f32x4::<0x88>(t, s), _mm512_shuffle_f32x4::<0xDD>(t, s))
        });
        // Within each block b: [u0 + u2, u1 + u3, w0 + w2, w1 + w3], u of v[8j + b] and w of
        // v[8j + 4 + b].
        let twos: [__m512; 2] = std::array::from_fn(|j| {
            let (u, w) = (fours[2 * j], fours[2 * j + 1]);
            _mm512_add_ps(_mm512_shuffle_ps::<0x44>(u, w), _mm512_shuffle_ps::<0xEE>(u, w))
        });
        // Within each block b: the sums of v[b], v[4 + b], v[8 + b], v[12 + b].
        let (p, q) = (twos[0], twos[1]);
        _mm512_add_ps(_mm512_shuffle_ps::<0x88>(p, q), _mm512_shuffle_ps::<0xDD>(p, q))
    }

    /// # Safety
    /// AVX-512 F present; `codes.len() == values.len()`.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn avx512_quantise(values: &[f32], scale: f32, codes: &mut [u8]) {
        let divisor = _mm512_set1_ps(scale);
        for (start, chunk) in (0..values.len()).step_by(16).map(|s| (s, (values.len() - s).min(16))) {
            let mask: __mmask16 = ((1u32 << chunk) - 1) as __mmask16;
            // SAFETY: lanes `start + l < values.len()` only (the mask drops the rest).
            let x = _mm512_div_ps(unsafe { _mm512_maskz_loadu_ps(mask, values.as_ptr().wrapping_add(start)) }, divisor);
            // NaN to 0 first, then the clamp: `round_to_code`'s `as i32` of a NaN is 0.
            let x = _mm512_maskz_mov_ps(_mm512_cmp_ps_mask::<_CMP_ORD_Q>(x, x), x);
            let x = _mm512_max_ps(_mm512_min_ps(x, _mm512_set1_ps(127.0)), _mm512_set1_ps(-127.0));
            let whole = _mm512_cvttps_epi32(x); // exact: |x| <= 127
            let fraction = _mm512_sub_ps(x, _mm512_cvtepi32_ps(whole));
            let up = _mm512_cmp_ps_mask::<_CMP_GE_OQ>(fraction, _mm512_set1_ps(0.5));
            let down = _mm512_cmp_ps_mask::<_CMP_LE_OQ>(fraction, _mm512_set1_ps(-0.5));
            let one = _mm512_set1_epi32(1);
            let rounded = _mm512_mask_sub_epi32(_mm512_mask_add_epi32(whole, up, whole, one), down, whole, one);
            // SAFETY: lanes `start + l < codes.len()` only.
            unsafe { _mm512_mask_cvtepi32_storeu_epi8(codes.as_mut_ptr().wrapping_add(start).cast(), mask, rounded) };
        }
    }

    /// # Safety
    /// AVX2 present; `codes.len() == values.len()`.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn avx2_quantise(values: &[f32], scale: f32, codes: &mut [u8]) {
        let divisor = _mm256_set1_ps(scale);
        let mut values_left = values.chunks_exact(8);
        let mut codes_left = codes.chunks_exact_mut(8);
        for (v, code) in (&mut values_left).zip(&mut codes_left) {
            // SAFETY: `v` holds 8 f32.
            let x = _mm256_div_ps(unsafe { _mm256_loadu_ps(v.as_ptr()) }, divisor);
            // NaN to 0 first, then the clamp, as `round_to_code`.
            let x = _mm256_and_ps(x, _mm256_cmp_ps::<_CMP_ORD_Q>(x, x));
            let x = _mm256_max_ps(_mm256_min_ps(x, _mm256_set1_ps(127.0)), _mm256_set1_ps(-127.0));
            let whole = _mm256_cvttps_epi32(x); // exact: |x| <= 127
            let fraction = _mm256_sub_ps(x, _mm256_cvtepi32_ps(whole));
            // A true comparison is all ones (-1): subtracting it adds one.
            let up = _mm256_castps_si256(_mm256_cmp_ps::<_CMP_GE_OQ>(fraction, _mm256_set1_ps(0.5)));
            let down = _mm256_castps_si256(_mm256_cmp_ps::<_CMP_LE_OQ>(fraction, _mm256_set1_ps(-0.5)));
            let rounded = _mm256_add_epi32(_mm256_sub_epi32(whole, up), down);
            let mut lanes = [0i32; 8];
            // SAFETY: `lanes` holds 8 i32.
            unsafe { _mm256_storeu_si256(lanes.as_mut_ptr().cast(), rounded) };
            for (c, l) in code.iter_mut().zip(lanes) {
                *c = l as i8 as u8;
            }
        }
        for (c, v) in codes_left.into_remainder().iter_mut().zip(values_left.remainder()) {
            *c = crate::matching::round_to_code(v / scale) as u8;
        }
    }

    /// Lanes `l + (l + 4)`, then `l + (l + 2)`, then `0 + 1`.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn reduce8(v: __m256) -> f32 {
        let four = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps::<1>(v));
        let two = _mm_add_ps(four, _mm_movehl_ps(four, four));
        let one = _mm_add_ss(two, _mm_shuffle_ps::<0b01>(two, two));
        _mm_cvtss_f32(one)
    }

    /// # Safety
    /// AVX2 + FMA present; every query at least `dim` long, every `out[q]` of one length
    /// `n`, `rows.len() >= n * dim`.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn avx2_dot_rows<const Q: usize>(
        queries: [&[f32]; Q],
        rows: &[zerocopy::little_endian::F32],
        dim: usize,
        out: [&mut [f32]; Q],
    ) {
        let full = dim / DOT_LANES;
        let tail = dim % DOT_LANES;
        let mask_lo = tail_mask256(tail.min(8));
        let mask_hi = tail_mask256(tail.saturating_sub(8));
        let q = queries.map(<[f32]>::as_ptr);
        for i in 0..out.first().map_or(0, |o| o.len()) {
            let r = rows[i * dim..].as_ptr().cast::<f32>();
            let mut lo = [_mm256_setzero_ps(); Q];
            let mut hi = [_mm256_setzero_ps(); Q];
            for c in 0..full {
                // SAFETY: `c * 16 + 16 <= dim`: inside row `i`.
                let r_lo = unsafe { _mm256_loadu_ps(r.wrapping_add(c * 16)) };
                // SAFETY: as above, the upper 8 of the 16.
                let r_hi = unsafe { _mm256_loadu_ps(r.wrapping_add(c * 16 + 8)) };
                for k in 0..Q {
                    // SAFETY: as above, inside query `k`.
                    let q_lo = unsafe { _mm256_loadu_ps(q[k].wrapping_add(c * 16)) };
                    // SAFETY: as above.
                    let q_hi = unsafe { _mm256_loadu_ps(q[k].wrapping_add(c * 16 + 8)) };
                    lo[k] = _mm256_fmadd_ps(r_lo, q_lo, lo[k]);
                    hi[k] = _mm256_fmadd_ps(r_hi, q_hi, hi[k]);
                }
            }
            if tail != 0 {
                let base = full * 16;
                // SAFETY: masked loads read only lanes `< tail`, i.e. indices `< dim`;
                // masked-off lanes do not fault. Row `i`:
                let r_lo = unsafe { _mm256_maskload_ps(r.wrapping_add(base), mask_lo) };
                // SAFETY: as above, lanes `8..tail` of row `i` (none when `tail <= 8`).
                let r_hi = unsafe { _mm256_maskload_ps(r.wrapping_add(base + 8), mask_hi) };
                for k in 0..Q {
                    // SAFETY: as above, query `k`.
                    let q_lo = unsafe { _mm256_maskload_ps(q[k].wrapping_add(base), mask_lo) };
                    // SAFETY: as above.
                    let q_hi = unsafe { _mm256_maskload_ps(q[k].wrapping_add(base + 8), mask_hi) };
                    // Masked-off lanes load 0: the canonical `fma(0, 0, acc)` past `dim`.
                    lo[k] = _mm256_fmadd_ps(r_lo, q_lo, lo[k]);
                    hi[k] = _mm256_fmadd_ps(r_hi, q_hi, hi[k]);
                }
            }
            for k in 0..Q {
                out[k][i] = reduce8(_mm256_add_ps(lo[k], hi[k]));
            }
        }
    }

    #[inline]
    #[target_feature(enable = "avx2")]
    fn tail_mask256(lanes: usize) -> __m256i {
        let lane_ids = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        _mm256_cmpgt_epi32(_mm256_set1_epi32(lanes as i32), lane_ids)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The packed form's bounds at `PACKED_MAX_DIM` (U8 and I8 elements up to 255 in
    /// magnitude, the VNNI offsets of 128), and scores at those bounds and at every position
    /// of a block unpack to themselves and the row they came from.
    #[test]
    fn packed_scores_fit_and_unpack_to_score_and_row() {
        let dim = PACKED_MAX_DIM as i64;
        let (max_dot, max_norm, max_acc) = (dim * 255 * 255, dim * 255 * 255, dim * 255 * 128);
        let max_score = 2 * max_dot + max_norm; // |2 a.b - |b|^2|
        let max_correction = max_norm + 256 * dim * 255; // |c_j| = ||b|^2 + f sum(b)|
        for bound in [16 * max_score + 15, 32 * max_acc, 16 * max_correction + 15] {
            assert!(bound <= i64::from(i32::MAX), "{bound}");
        }
        let max_score = max_score as i32;
        for first_index in [0u32, 256, 512 + 240] {
            for (score, d) in [(max_score, 0u32), (-max_score, 15), (0, 7), (-1, 3), (1, 12)] {
                let block = first_index + 16 * 3;
                let row = block + d;
                let mut correction = [0i32; 1];
                pack_corrections(row, &mut correction);
                // The kernel's `32 acc - c'_j` for a row with `c_j = 0` and `2 acc = score`.
                let packed = 16 * score + (15 - (row & 15) as i32);
                assert_eq!(packed, 16 * score - correction[0]);
                let (mut b1, mut b2, mut i1) = ([packed], [packed - 16], [block]);
                unpack_best(&mut BestInt { best1: &mut b1, best2: &mut b2, index1: &mut i1 }, 1);
                assert_eq!((b1[0], b2[0], i1[0]), (score, score - 1, row), "score {score} row {row}");
            }
        }
        // Packed scores order as scores do; equal scores by position, so a tie leaves
        // best2 == best1.
        let pack = |score: i32, row: u32| 16 * score + (15 - (row & 15) as i32);
        assert!(pack(5, 15) > pack(4, 0));
        assert!(pack(5, 1) > pack(5, 2));
    }

    /// Several queries at once give, on every kernel, the bits of the scalar reference one
    /// query at a time: tails of every length, rows shorter than one vector, row counts
    /// below, at and beyond the AVX-512 kernel's blocks of sixteen dot products.
    #[test]
    fn dot_rows_of_several_queries_equal_scalar_on_every_kernel() {
        let mut rng = crate::rng::SplitMix64::new(11);
        let mut value = || (rng.next_f64() as f32 - 0.5) * 3.0;
        for count in [3usize, 7, 16, 37] {
            for dim in [1usize, 3, 8, 9, 15, 16, 17, 24, 31, 33, 64, 127, 128, 130] {
                let rows: Vec<zerocopy::little_endian::F32> =
                    (0..count * dim).map(|_| zerocopy::little_endian::F32::new(value())).collect();
                let queries: Vec<Vec<f32>> = (0..4).map(|_| (0..dim).map(|_| value()).collect()).collect();
                let expected: Vec<Vec<u32>> = queries
                    .iter()
                    .map(|q| rows.chunks_exact(dim).map(|r| dot_scalar(q, r).to_bits()).collect())
                    .collect();
                for kernel in Kernel::available() {
                    let mut out = vec![vec![0.0f32; count]; 4];
                    let [a, b, c, d] = &mut out[..] else { unreachable!() };
                    let [qa, qb, qc, qd] = [&queries[0], &queries[1], &queries[2], &queries[3]];
                    dot_rows_many(kernel, [qa, qb, qc, qd], &rows, dim, [a, b, c, d]);
                    let got: Vec<Vec<u32>> = out.iter().map(|o| o.iter().map(|v| v.to_bits()).collect()).collect();
                    assert_eq!(got, expected, "{kernel:?}, {count} rows of {dim}, four queries");
                    let mut one = vec![0.0f32; count];
                    dot_rows(kernel, &queries[2], &rows, dim, &mut one);
                    let got: Vec<u32> = one.iter().map(|v| v.to_bits()).collect();
                    assert_eq!(got, expected[2], "{kernel:?}, {count} rows of {dim}, one query");
                }
            }
        }
    }

    /// Every kernel's codes are `round_to_code`'s, at the rounding's edges (halves, the
    /// clamp, infinities, NaN, signed zeros) and on random values, for every length up to
    /// past two vectors.
    #[test]
    fn quantised_codes_equal_round_to_code_on_every_kernel() {
        let mut rng = crate::rng::SplitMix64::new(17);
        let edges = [
            0.0f32,
            -0.0,
            0.5,
            -0.5,
            1.5,
            -1.5,
            0.49999997,
            -0.49999997,
            126.5,
            -126.5,
            127.0,
            -127.0,
            127.6,
            -127.6,
            1e9,
            -1e9,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
            -f32::NAN,
            f32::MIN_POSITIVE,
        ];
        let mut values: Vec<f32> = edges.iter().flat_map(|&e| [e, e * 3.0]).collect();
        values.extend((0..200).map(|_| (rng.next_f64() as f32 - 0.5) * 900.0));
        for scale in [1.0f32, 3.0, 0.37] {
            for len in (0..40).chain([values.len()]) {
                let values = &values[..len];
                let expected: Vec<u8> =
                    values.iter().map(|v| crate::matching::round_to_code(v / scale) as u8).collect();
                for kernel in Kernel::available() {
                    let mut codes = vec![0xAAu8; len];
                    quantise_codes(kernel, values, scale, &mut codes);
                    assert_eq!(codes, expected, "{kernel:?}, scale {scale}, {len} values");
                }
            }
        }
    }

    #[test]
    fn row_corrections_equal_scalar_on_every_kernel() {
        let mut rng = crate::rng::SplitMix64::new(3);
        // Row counts below, at and beyond the AVX-512 kernel's groups of 16 rows.
        for (dim, count) in
            [1usize, 4, 15, 16, 17, 31, 32, 33, 64, 127, 128, 130].into_iter().zip([9, 16, 37].into_iter().cycle())
        {
            let rows: Vec<u8> = (0..count * dim).map(|_| rng.below(256) as u8).collect();
            for signed in [false, true] {
                for factor in [-256, 0, 256] {
                    let expected: Vec<i32> =
                        rows.chunks_exact(dim).map(|r| scalar_correction(r, signed, factor)).collect();
                    for kernel in Kernel::available() {
                        let mut got = vec![0; count];
                        row_corrections(kernel, &rows, dim, signed, factor, &mut got);
                        assert_eq!(got, expected, "{kernel:?} dim {dim}, {count} rows, signed {signed}");
                    }
                }
            }
        }
        // The extremes: all 255 (U8) and all -128 (I8).
        let rows = vec![255u8; 128];
        let mut got = [0];
        for kernel in Kernel::available() {
            row_corrections(kernel, &rows, 128, false, -256, &mut got);
            assert_eq!(got[0], 128 * 255 * 255 - 256 * 128 * 255);
            row_corrections(kernel, &[0x80; 128], 128, true, 256, &mut got);
            assert_eq!(got[0], 128 * 128 * 128 - 256 * 128 * 128);
            row_corrections(kernel, &[0x7f; 130], 130, true, 256, &mut got);
            assert_eq!(got[0], 130 * 127 * 127 + 256 * 130 * 127);
            // The largest dimension: the largest norms and sums.
            row_corrections(kernel, &[255; 8192], 8192, false, -256, &mut got);
            assert_eq!(got[0], 8192 * 255 * 255 - 256 * 8192 * 255, "{kernel:?}");
            row_corrections(kernel, &[0x80; 8192], 8192, true, 0, &mut got);
            assert_eq!(got[0], 8192 * 128 * 128, "{kernel:?}");
        }
    }

    #[test]
    fn every_kernel_resolves_along_its_architecture_chain() {
        for kernel in Kernel::ALL {
            let resolved = kernel.resolve();
            assert!(resolved.is_supported() && resolved <= kernel, "{kernel:?} -> {resolved:?}");
            // `resolved` is `kernel` or one of its fallbacks.
            let mut chain = Some(kernel);
            while chain.is_some_and(|k| k != resolved) {
                chain = chain.and_then(Kernel::fallback);
            }
            assert_eq!(chain, Some(resolved), "{kernel:?} resolved off its chain");
            assert_eq!(match_lanes(resolved) > 1, resolved != Kernel::Scalar);
        }
        assert!(Kernel::available().all(|k| Kernel::ALL.contains(&k)));
        #[cfg(all(target_arch = "aarch64", target_endian = "little"))]
        {
            assert!(Kernel::Neon.is_supported(), "NEON is part of every aarch64 core");
            assert_eq!(Kernel::Avx512Vnni.resolve(), Kernel::Scalar);
        }
        #[cfg(target_arch = "x86_64")]
        assert_eq!(Kernel::NeonDotprod.resolve(), Kernel::Scalar);
    }
}
