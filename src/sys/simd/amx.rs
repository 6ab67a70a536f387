//! The Intel AMX kernel of integer descriptor matching (Sapphire Rapids and later Xeons).
//!
//! One `tdpbusd` (U8 db) or `tdpbsud` (I8 db, and the int8 spread of I4 and I2) multiplies a
//! tile of 16 db rows x 64 bytes by a tile of 64 bytes x 16 query lanes into 16 x 16 i32
//! dot products: 16,384 multiply-adds, 256 times one `vpdpbusd zmm`. The operands are the
//! layouts the VNNI kernel already reads, so nothing is copied: a db tile is 16 raw rows at
//! a stride of `dim` bytes straight from the map, and a query tile is 16 of one query
//! group's 4-byte chunks (the group's layout is exactly AMX's "VNNI format" of the second
//! operand). The same flipped operands as VNNI (see `matching`) give the same exact
//! integers, and the dot products then go through the same best-two update in increasing db
//! index, so every result is identical to the VNNI and scalar kernels'.
//!
//! Blocks: 2 db tiles x 2 query groups (four 16 x 16 accumulator tiles, `tmm0..tmm3`; db
//! tiles `tmm4`, `tmm5`; query tiles `tmm6`, `tmm7`), `dim / 64` steps deep. Only whole
//! 16-row db blocks run here (`dim % 64 == 0`); the caller runs a tile's last `count % 16`
//! rows on VNNI.
//!
//! Permission: Linux turns on the 8 KiB tile-data register state only for processes that
//! ask for it (`arch_prctl(ARCH_REQ_XCOMP_PERM, XFEATURE_XTILEDATA)`, Linux 5.16 and
//! later). [`is_available`] asks once per process; when the kernel refuses (an older
//! kernel, or a host program whose alternate signal stacks are too small for the larger
//! signal frame) the matcher stays on VNNI. Each call configures the tiles of its own
//! thread (`ldtilecfg`) and releases them at the end (`tilerelease`), so a thread holds the
//! tile state only while it matches.

use std::arch::asm;
use std::arch::x86_64::*;
use std::sync::OnceLock;

use super::x86::{load512 as load, prefetch_lines, store512 as store};
use super::{BestInt, IntTile};

/// Db rows per AMX tile (and per accumulator tile's rows).
pub(super) const ROWS: usize = 16;

/// Whether this CPU has AMX-TILE and AMX-INT8 (CPUID leaf 7) and the operating system
/// granted this process the tile state. Asked once per process.
pub(super) fn is_available() -> bool {
    static AVAILABLE: OnceLock<bool> = OnceLock::new();
    *AVAILABLE.get_or_init(|| cpu_has_amx_int8() && request_tile_state())
}

fn cpu_has_amx_int8() -> bool {
    if __cpuid(0).eax < 7 {
        return false;
    }
    let edx = __cpuid_count(7, 0).edx;
    let (amx_tile, amx_int8) = (edx & (1 << 24) != 0, edx & (1 << 25) != 0);
    amx_tile && amx_int8
}

#[cfg(target_os = "linux")]
fn request_tile_state() -> bool {
    const ARCH_REQ_XCOMP_PERM: libc::c_long = 0x1023;
    const XFEATURE_XTILEDATA: libc::c_long = 18;
    // SAFETY: `arch_prctl` with ARCH_REQ_XCOMP_PERM takes two integers and reads or writes
    // no memory of ours; it only widens what the process may use (an error leaves it as it
    // was, and we then never execute an AMX instruction).
    let status = unsafe { libc::syscall(libc::SYS_arch_prctl, ARCH_REQ_XCOMP_PERM, XFEATURE_XTILEDATA) };
    status == 0
}

// Other systems enable the state their own way (or not at all): the matcher stays on VNNI.
#[cfg(not(target_os = "linux"))]
fn request_tile_state() -> bool {
    false
}

/// `ldtilecfg`'s 64-byte operand: palette 1, eight tiles of 16 rows x 64 bytes.
#[repr(C, align(64))]
struct TileConfig([u8; 64]);

const CONFIG: TileConfig = {
    let mut bytes = [0u8; 64];
    bytes[0] = 1; // palette 1
    let mut tile = 0;
    while tile < 8 {
        bytes[16 + 2 * tile] = 64; // bytes per row (u16, little-endian)
        bytes[48 + tile] = ROWS as u8; // rows
        tile += 1;
    }
    TileConfig(bytes)
};

/// The four accumulator tiles of one block, stored as 16 x 16 i32 each.
#[repr(C, align(64))]
struct Accumulators([i32; 4 * ROWS * 16]);

/// Updates `best` for query groups `0..groups` with the tile's first `tile.count / 16 * 16`
/// rows and returns that row count; the caller matches the rest.
///
/// # Safety
/// [`is_available`] returned true; AVX-512 F/BW present; `dim % 64 == 0`, `dim > 0`;
/// `query.len() >= groups * dim * 16`; `tile.raw_rows.len() >= tile.count * dim`;
/// `tile.corrections.len() >= tile.count`; best slices `>= groups * 16`; indices fit in i32.
#[target_feature(enable = "avx512f,avx512bw")]
pub(super) unsafe fn amx_tile(
    query: &[u8],
    groups: usize,
    dim: usize,
    tile: &IntTile<'_>,
    best: &mut BestInt<'_>,
) -> usize {
    let rows = tile.count / ROWS * ROWS;
    if rows == 0 || groups == 0 {
        return 0;
    }
    let group_bytes = dim * 16;
    let mut acc = Accumulators([0; 4 * ROWS * 16]);
    // SAFETY: the process has the tile state (caller's contract); the operand is 64 valid
    // bytes of a palette-1 configuration.
    unsafe { asm!("ldtilecfg [{}]", in(reg) CONFIG.0.as_ptr(), options(nostack, readonly)) };
    for group in (0..groups).step_by(2) {
        // An odd last group runs against itself as the second: its results are dropped.
        let pair = [group, (group + 1).min(groups - 1)];
        let q = pair.map(|g| &query[g * group_bytes..(g + 1) * group_bytes]);
        let lane0 = [pair[0] * 16, pair[1] * 16];
        let mut b1 = [load(best.best1, lane0[0]), load(best.best1, lane0[1])];
        let mut b2 = [load(best.best2, lane0[0]), load(best.best2, lane0[1])];
        let mut i1 = [load(best.index1, lane0[0]), load(best.index1, lane0[1])];
        // The first pair spreads the prefetch of the next tile over its blocks.
        let lines_per_block = if group == 0 { tile.prefetch.len().div_ceil(64).div_ceil(rows / ROWS) } else { 0 };
        let mut j = 0;
        while j < rows {
            // Two db tiles, or the last one twice (its second results dropped).
            let tiles = if j + 2 * ROWS <= rows { 2 } else { 1 };
            prefetch_lines(tile.prefetch, j / ROWS * lines_per_block, lines_per_block * tiles);
            let a = [j, j + (tiles - 1) * ROWS].map(|first| &tile.raw_rows[first * dim..(first + ROWS) * dim]);
            // SAFETY: tile state configured above; every tile load reads 16 rows of 64 bytes:
            // db rows `j..j + 32` (or `j..j + 16` twice) of `dim` bytes within the tile's
            // `count * dim` bytes, and query rows (4-byte chunks) of one group within its
            // `dim * 16` bytes, at `64 * step` (step < dim / 64); the store writes the 4 KiB
            // of `acc`.
            unsafe { block(a, q, dim, tile.db_signed, &mut acc) };
            for t in 0..tiles {
                for d in 0..ROWS {
                    let row = j + t * ROWS + d;
                    // Shared by both groups; each group still sees the rows in order.
                    let c = _mm512_set1_epi32(tile.corrections[row]);
                    let index = _mm512_set1_epi32((tile.first_index as usize + row) as i32);
                    for g in 0..2 {
                        let dots = load(&acc.0, (2 * t + g) * ROWS * 16 + d * 16);
                        let s = _mm512_sub_epi32(_mm512_add_epi32(dots, dots), c);
                        let better = _mm512_cmpgt_epi32_mask(s, b1[g]);
                        b2[g] = _mm512_max_epi32(b2[g], _mm512_min_epi32(b1[g], s));
                        b1[g] = _mm512_max_epi32(b1[g], s);
                        i1[g] = _mm512_mask_mov_epi32(i1[g], better, index);
                    }
                }
            }
            j += tiles * ROWS;
        }
        // An odd last group's two copies hold the same state: it is stored once.
        let distinct = if pair[1] == pair[0] { 1 } else { 2 };
        for g in 0..distinct {
            store(best.best1, lane0[g], b1[g]);
            store(best.best2, lane0[g], b2[g]);
            store(best.index1, lane0[g], i1[g]);
        }
    }
    // SAFETY: returns the tile state to its initial state; touches no memory.
    unsafe { asm!("tilerelease", options(nostack, nomem)) };
    rows
}

/// One block: `acc` = the 2 x 2 products of db tiles `a` by query groups `q`, `dim / 64`
/// steps deep.
///
/// # Safety
/// Tile state configured by [`CONFIG`] on this thread (lengths are asserted).
#[inline]
unsafe fn block(a: [&[u8]; 2], q: [&[u8]; 2], dim: usize, db_signed: bool, acc: &mut Accumulators) {
    // The loads below rely on these lengths.
    assert!(dim.is_multiple_of(64) && a.iter().all(|t| t.len() >= ROWS * dim) && q.iter().all(|g| g.len() >= 16 * dim));
    // SAFETY: tile state configured (caller's contract); registers only.
    unsafe { asm!("tilezero tmm0", "tilezero tmm1", "tilezero tmm2", "tilezero tmm3", options(nostack, nomem)) };
    for step in 0..dim / 64 {
        let (a0, a1) = (a[0][64 * step..].as_ptr(), a[1][64 * step..].as_ptr());
        let (q0, q1) = (q[0][1024 * step..].as_ptr(), q[1][1024 * step..].as_ptr());
        // SAFETY: each load reads 16 rows of 64 bytes: the db tiles' rows at a stride of
        // `dim` from byte `64 * step` of the first (within its 16 rows of `dim` bytes, as
        // `64 * step + 64 <= dim`), and 16 consecutive 64-byte chunks of a query group from
        // byte `1024 * step` (within its `dim * 16` bytes).
        unsafe {
            asm!(
                "tileloadd tmm4, [{a0} + {stride}*1]",
                "tileloadd tmm5, [{a1} + {stride}*1]",
                "tileloadd tmm6, [{q0} + {sixty_four}*1]",
                "tileloadd tmm7, [{q1} + {sixty_four}*1]",
                a0 = in(reg) a0, a1 = in(reg) a1, q0 = in(reg) q0, q1 = in(reg) q1,
                stride = in(reg) dim, sixty_four = in(reg) 64usize,
                options(nostack, readonly),
            )
        };
        if db_signed {
            // SAFETY: registers only. I8 db (signed) x query flipped to u8.
            unsafe {
                asm!(
                    "tdpbsud tmm0, tmm4, tmm6",
                    "tdpbsud tmm1, tmm4, tmm7",
                    "tdpbsud tmm2, tmm5, tmm6",
                    "tdpbsud tmm3, tmm5, tmm7",
                    options(nostack, nomem)
                )
            };
        } else {
            // SAFETY: registers only. U8 db (unsigned) x query flipped to i8.
            unsafe {
                asm!(
                    "tdpbusd tmm0, tmm4, tmm6",
                    "tdpbusd tmm1, tmm4, tmm7",
                    "tdpbusd tmm2, tmm5, tmm6",
                    "tdpbusd tmm3, tmm5, tmm7",
                    options(nostack, nomem)
                )
            };
        }
    }
    let out = acc.0.as_mut_ptr();
    // SAFETY: each store writes 16 rows of 64 bytes at a stride of 64, i.e. one 1 KiB
    // quarter of `acc` (4 KiB, exclusively borrowed).
    unsafe {
        asm!(
            "tilestored [{c0} + {sixty_four}*1], tmm0",
            "tilestored [{c1} + {sixty_four}*1], tmm1",
            "tilestored [{c2} + {sixty_four}*1], tmm2",
            "tilestored [{c3} + {sixty_four}*1], tmm3",
            c0 = in(reg) out, c1 = in(reg) out.wrapping_add(256), c2 = in(reg) out.wrapping_add(512),
            c3 = in(reg) out.wrapping_add(768), sixty_four = in(reg) 64usize,
            options(nostack),
        )
    };
}

/// `iterations` x 4 independent `tdpbusd` (16,384 multiply-adds each) on zeroed tiles, for
/// `map-tools bench`'s peak-rate probe; returns the multiply-adds done.
///
/// # Safety
/// [`is_available`] returned true.
#[cfg(feature = "tools")]
pub(crate) unsafe fn peak_tdpbusd(iterations: u64) -> u64 {
    // SAFETY: the process has the tile state (caller's contract); the loop reads only the
    // 64-byte configuration and touches tile registers; `tilerelease` ends it.
    unsafe {
        asm!(
            "ldtilecfg [{cfg}]",
            "tilezero tmm0", "tilezero tmm1", "tilezero tmm2", "tilezero tmm3",
            "tilezero tmm4", "tilezero tmm5", "tilezero tmm6", "tilezero tmm7",
            "2:",
            "tdpbusd tmm0, tmm4, tmm6", "tdpbusd tmm1, tmm4, tmm7",
            "tdpbusd tmm2, tmm5, tmm6", "tdpbusd tmm3, tmm5, tmm7",
            "dec {n}",
            "jnz 2b",
            "tilerelease",
            cfg = in(reg) CONFIG.0.as_ptr(),
            n = inout(reg) iterations.max(1) => _,
            options(nostack, readonly),
        );
    }
    iterations.max(1) * 4 * 16 * 16 * 64
}
