//! Local descriptor matching: 2-nearest-neighbour search with Lowe's ratio test.
//!
//! The paper matches the query's local features against each retrieved database image
//! separately: for every query descriptor, its two nearest neighbours (L2) among the
//! image's descriptors; the match to the nearest is kept when `d1 < ratio * d2` (ratio 0.9
//! in the paper). We compare squared distances against `ratio^2`, exactly (see
//! [`ratio_test`]).
//!
//! # Design
//! A query is prepared once ([`PreparedQuery::set`]: widening, lane interleaving, norms)
//! and can then be shared read-only by several threads, each with its own
//! [`MatchScratch`]; [`Matcher`] bundles one of each for the single-thread case. All buffers
//! are allocated in the constructors: [`PreparedQuery::set`] and [`MatchScratch::match_image`]
//! never allocate.
//!
//! # Kernels and exactness
//! - `U8` and `I8`: all-integer and exact. `|a-b|^2 = |a|^2 + |b|^2 - 2 a.b`; AVX-512 VNNI
//!   computes `a.b` with `vpdpbusd` (u8 x i8) on the query flipped by `^ 0x80` (so
//!   `a.b = a.(b-128) + 128 sum(a)` for U8, symmetric for I8), AVX2 with `vpmaddwd` on
//!   widened i16, NEON with `umull`/`uadalp` (u8 x u8 or i8 x i8 into u16/i16 products summed
//!   in 32-bit lanes), NEON dot product with `udot`/`sdot`, the scalar path directly as
//!   `sum (a-b)^2`. I4 and I2 rows are spread to int8 per tile for these kernels, except
//!   on AVX2, which multiplies their codes (see [`DescriptorKind::I4`]) with `vpmaddubsw`
//!   (code u8 x query i8) and corrects by the query's sum: twice `vpmaddwd`'s multiply-adds
//!   per instruction. All give identical distances. VNNI needs `dim % 4 == 0`; other
//!   dimensions run AVX2. The NEON kernels work on rows padded with zeros to whole 16-byte
//!   vectors (the query when prepared, the db tiles of a `dim % 16 != 0` map when matched).
//! - `F16`: widened to f32, distance `sum (q-d)^2` accumulated per descriptor in increasing
//!   dimension order with one FMA per element, from `+0.0`. The SIMD kernels put 16, 8 or 4
//!   query descriptors in the lanes of a register, so each lane runs exactly that chain and
//!   the scalar path (`f32::mul_add`) reproduces it bit for bit.
//! - Ties: db descriptors are scanned in increasing index and only a strictly smaller
//!   distance replaces the nearest, so the lower db index wins a tie. Two db descriptors at
//!   the same distance make `d1 == d2`, which the ratio test rejects.
//!
//! # Fewer than two db descriptors
//! With 0 or 1 db descriptors (or, for F16, when no second finite distance exists) there is
//! no second neighbour and the ratio test cannot be applied: no match is produced.
//!
//! # Distances reported
//! [`RatioMatch::dist_sq`] is the squared L2 distance to the nearest neighbour as `f32`. For
//! the integer kinds it is an exact integer whenever it is below `2^24` (always for 128-d
//! SIFT: at most `128 * 255^2 < 2^24`), rounded to nearest above; the ratio test itself
//! always uses the exact integer values.

mod projection;
mod scalar;

pub use projection::{DescriptorProjector, ProjectionError, round_to_code};

/// The machine's multiply-add limits that `map-tools bench` measures the matcher against.
#[cfg(feature = "tools")]
pub use crate::sys::probes::{PeakRates, peak_fma_rate, peak_madd_rate};
pub use crate::sys::simd::Kernel;
use crate::sys::simd::{self, BestF32, BestInt, F32Tile, IntTile, match_lanes, neon_row_bytes};
use zerocopy::FromBytes;

/// How a descriptor's elements are stored (the code is the map's on-disk code).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum DescriptorKind {
    /// Unsigned bytes 0..=255 (SIFT as COLMAP stores it).
    U8 = 0,
    /// IEEE 754 binary16, little-endian `u16` per element.
    F16 = 1,
    /// Signed bytes (quantised floats, or a projected code).
    I8 = 2,
    /// Signed 4-bit codes, two per byte (element `2i` in the low nibble, `2i + 1` in the
    /// high one), each nibble `n` in -8..=7 standing for the int8 value `16 n`. Only the
    /// database side is stored so: queries against it are int8 at the same scale
    /// (`map-tools pack --descriptors pca64-int4`, projected by the runtime), and each db
    /// tile is spread to int8 bytes (one shift or mask per byte) for the int8 kernels.
    I4 = 3,
    /// 2-bit codes, four per byte (element `4i + j` in bits `2j..2j + 2`), each code `c`
    /// in 0..=3 standing for the int8 value `32 (2c - 3)`: -96, -32, 32, 96. Like I4, only
    /// the database side (`map-tools pack --descriptors pca128-int2`); queries are int8.
    I2 = 4,
}

impl DescriptorKind {
    /// The kind with map code `code`, if any.
    pub fn from_code(code: u32) -> Option<Self> {
        match code {
            0 => Some(Self::U8),
            1 => Some(Self::F16),
            2 => Some(Self::I8),
            3 => Some(Self::I4),
            4 => Some(Self::I2),
            _ => None,
        }
    }

    /// The map code.
    pub fn code(self) -> u32 {
        self as u32
    }

    /// Short name (`"u8"`, `"f16"`, `"i8"`, `"i4"`, `"i2"`).
    pub fn name(self) -> &'static str {
        match self {
            Self::U8 => "u8",
            Self::F16 => "f16",
            Self::I8 => "i8",
            Self::I4 => "i4",
            Self::I2 => "i2",
        }
    }

    /// Bytes of one stored descriptor of `dim` elements (I4: two per byte, I2: four, rounded
    /// up).
    pub fn row_bytes(self, dim: usize) -> usize {
        match self {
            Self::U8 | Self::I8 => dim,
            Self::F16 => 2 * dim,
            Self::I4 => dim.div_ceil(2),
            Self::I2 => dim.div_ceil(4),
        }
    }

    /// Bytes of one element of the map's DESCRIPTORS section (a byte for I4 and I2).
    pub fn section_element_size(self) -> usize {
        match self {
            Self::U8 | Self::I8 | Self::I4 | Self::I2 => 1,
            Self::F16 => 2,
        }
    }

    /// Bytes of one query descriptor of `dim` elements matched against this kind (I4, I2:
    /// the query is int8).
    pub fn query_row_bytes(self, dim: usize) -> usize {
        match self {
            Self::I4 | Self::I2 => dim,
            kind => kind.row_bytes(dim),
        }
    }

    /// Codes narrower than a byte (I4, I2): spread to int8 before matching, or multiplied as
    /// codes where [`Self::matched_as_codes`].
    pub fn is_packed(self) -> bool {
        matches!(self, Self::I4 | Self::I2)
    }

    /// `kernel` (as [`Kernel::resolve`] gives it) multiplies this kind's codes rather than
    /// their int8 values: I4 and I2 on AVX2 (`vpmaddubsw` takes the codes unsigned, and their
    /// small range lets it sum in i16). Every other kernel spreads the codes to int8 first.
    pub fn matched_as_codes(self, kernel: Kernel) -> bool {
        self.is_packed() && kernel == Kernel::Avx2
    }

    /// I4, I2: each element as an unsigned code `u` whose int8 value is `(u << shift) -
    /// offset` (I4: `u = n + 8`; I2: `u = c`), for the AVX2 kernel that multiplies codes.
    fn code_form(self) -> Option<CodeForm> {
        match self {
            Self::I4 => Some(CodeForm { max_code: 15, shift: 4, offset: 128 }),
            Self::I2 => Some(CodeForm { max_code: 3, shift: 6, offset: 96 }),
            _ => None,
        }
    }

    fn is_integer(self) -> bool {
        matches!(self, Self::U8 | Self::I8 | Self::I4 | Self::I2)
    }

    /// Integer values are signed (I8, and I4, I2 with their int8 queries).
    fn is_signed(self) -> bool {
        matches!(self, Self::I8 | Self::I4 | Self::I2)
    }
}

/// How the codes of a packed kind stand for int8 values (see [`DescriptorKind::code_form`]).
#[derive(Clone, Copy, Debug)]
// Only x86-64's code kernel reads the code's range and shift.
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
struct CodeForm {
    max_code: u8,
    shift: u32,
    offset: i32,
}

/// Spreads I4 or I2 rows into rows of `dim.div_ceil(4) * 4` code bytes (see
/// [`DescriptorKind::code_form`]; bytes past `dim` hold any code).
#[cfg(target_arch = "x86_64")]
fn spread_codes(kind: DescriptorKind, packed: &[u8], dim: usize, out: &mut [u8]) {
    let row_bytes = kind.row_bytes(dim);
    let out_row = dim.div_ceil(4) * 4;
    for (row, packed_row) in out.chunks_exact_mut(out_row).zip(packed.chunks_exact(row_bytes)) {
        if kind == DescriptorKind::I2 {
            // Bits 2j..2j + 2 of the byte to byte j of the word.
            for (quad, &byte) in row.chunks_exact_mut(4).zip(packed_row) {
                let x = u32::from(byte);
                quad.copy_from_slice(&((x | x << 6 | x << 12 | x << 18) & 0x0303_0303).to_le_bytes());
            }
        } else {
            // A nibble `n` in two's complement to `n + 8`: its sign bit flipped.
            for (pair, &byte) in row.chunks_exact_mut(2).zip(packed_row) {
                pair[0] = (byte & 0x0f) ^ 8;
                pair[1] = (byte >> 4) ^ 8;
            }
            row[2 * packed_row.len()..].fill(0);
        }
    }
}

/// `|b|^2` of every I4 or I2 packed row (`out.len()` rows), from the packed bytes: a table
/// per whole byte, the last byte's elements one by one.
#[cfg(target_arch = "x86_64")]
fn packed_corrections(kind: DescriptorKind, packed: &[u8], dim: usize, out: &mut [i32]) {
    let per_byte = if kind == DescriptorKind::I2 { 4 } else { 2 };
    let table = if kind == DescriptorKind::I2 { &I2_SQUARES } else { &I4_SQUARES };
    let whole = dim / per_byte;
    for (c, row) in out.iter_mut().zip(packed.chunks_exact(kind.row_bytes(dim))) {
        let mut sum: i32 = row[..whole].iter().map(|&b| table[usize::from(b)]).sum();
        if let Some(&last) = row.get(whole) {
            let mut spread = [0u8; 4];
            unpack(kind, &[last], per_byte, &mut spread[..per_byte]);
            sum += spread[..dim % per_byte].iter().map(|&v| i32::from(v as i8).pow(2)).sum::<i32>();
        }
        *c = sum;
    }
}

/// The squared int8 values of one packed byte, summed (I2: its four elements as
/// [`I2_SPREAD`] spreads them, I4: its two as [`unpack_i4`] does).
#[cfg(target_arch = "x86_64")]
const fn byte_squares(per_byte: usize) -> [i32; 256] {
    let mut table = [0i32; 256];
    let mut byte = 0;
    while byte < 256 {
        let values = if per_byte == 4 { I2_SPREAD[byte] } else { [(byte as u8) << 4, byte as u8 & 0xf0, 0, 0] };
        let mut j = 0;
        while j < 4 {
            let v = values[j] as i8 as i32;
            table[byte] += v * v;
            j += 1;
        }
        byte += 1;
    }
    table
}

#[cfg(target_arch = "x86_64")]
const I2_SQUARES: [i32; 256] = byte_squares(4);
#[cfg(target_arch = "x86_64")]
const I4_SQUARES: [i32; 256] = byte_squares(2);

/// Spreads I4 or I2 rows into int8 rows of `dim` bytes (see [`DescriptorKind::I4`],
/// [`DescriptorKind::I2`]).
fn unpack(kind: DescriptorKind, packed: &[u8], dim: usize, out: &mut [u8]) {
    if kind == DescriptorKind::I2 {
        unpack_i2(packed, dim, out);
    } else {
        unpack_i4(packed, dim, out);
    }
}

/// The four int8 values of every I2 byte, in element order: one lookup per byte.
const I2_SPREAD: [[u8; 4]; 256] = {
    const VALUES: [u8; 4] = [(-96i8) as u8, (-32i8) as u8, 32, 96];
    let mut table = [[0u8; 4]; 256];
    let mut byte = 0;
    while byte < 256 {
        let mut j = 0;
        while j < 4 {
            table[byte][j] = VALUES[(byte >> (2 * j)) & 3];
            j += 1;
        }
        byte += 1;
    }
    table
};

/// Spreads I2 rows (`dim.div_ceil(4)` bytes each) into int8 rows: code `c` becomes
/// `32 (2c - 3)`.
fn unpack_i2(packed: &[u8], dim: usize, out: &mut [u8]) {
    let row_bytes = dim.div_ceil(4);
    for (row, packed_row) in out.chunks_exact_mut(dim).zip(packed.chunks_exact(row_bytes)) {
        let (quads, tail) = row.split_at_mut(dim - dim % 4);
        for (quad, &byte) in quads.chunks_exact_mut(4).zip(packed_row) {
            quad.copy_from_slice(&I2_SPREAD[usize::from(byte)]);
        }
        if let Some(&byte) = packed_row.get(quads.len() / 4) {
            tail.copy_from_slice(&I2_SPREAD[usize::from(byte)][..tail.len()]);
        }
    }
}

/// Spreads I4 rows (`dim.div_ceil(2)` bytes each) into int8 rows of `dim` bytes, each
/// nibble `n` becoming `16 n`: the low nibble by a shift, the high one by a mask.
fn unpack_i4(packed: &[u8], dim: usize, out: &mut [u8]) {
    let row_bytes = dim.div_ceil(2);
    for (row, packed_row) in out.chunks_exact_mut(dim).zip(packed.chunks_exact(row_bytes)) {
        let (pairs, tail) = row.split_at_mut(dim - dim % 2);
        for (pair, &byte) in pairs.chunks_exact_mut(2).zip(packed_row) {
            pair[0] = byte << 4;
            pair[1] = byte & 0xf0;
        }
        if let (Some(last), Some(&byte)) = (tail.first_mut(), packed_row.last()) {
            *last = byte << 4;
        }
    }
}

/// A query descriptor matched to a db descriptor of one image, accepted by the ratio test.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct RatioMatch {
    /// Index of the query descriptor (in the order given to [`PreparedQuery::set`]).
    pub query: u32,
    /// Index of the db descriptor within the image.
    pub db: u32,
    /// Squared L2 distance in descriptor units (see the module docs on exactness).
    pub dist_sq: f32,
}

/// What [`MatchScratch::match_image`] did.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct MatchSummary {
    /// Matches written to the front of `out`, sorted by query index.
    pub written: usize,
    /// Accepted matches that did not fit in `out` (the highest query indices).
    pub dropped: usize,
}

/// Errors of the matcher: bad input sizes or parameters, never a panic.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum MatchError {
    /// The prepared query and the scratch were made for different shapes.
    #[error("matcher parts disagree: dimension {expected} vs {got}")]
    DimensionMismatch {
        /// Dimension of the prepared query.
        expected: usize,
        /// Dimension of the scratch.
        got: usize,
    },
    /// The prepared query and the scratch were made for a different kind, kernel or capacity.
    #[error("the scratch was not made for this prepared query (kind, kernel or capacity)")]
    ScratchMismatch,
    /// A descriptor buffer is not `count * dim * element_size` bytes long.
    #[error("descriptor buffer has {got} bytes, expected count * dim * element size = {expected}")]
    ByteLength {
        /// `count * dim * element_size` (saturating).
        expected: usize,
        /// The buffer's length.
        got: usize,
    },
    /// More descriptors than the matcher was built for (queries), or than indices can hold
    /// (db, `i32::MAX`).
    #[error("{requested} descriptors exceed the capacity {capacity}")]
    CapacityExceeded {
        /// The count asked for.
        requested: usize,
        /// The maximum.
        capacity: usize,
    },
    /// The ratio is not in `(0, 1]`.
    #[error("ratio-test threshold must be in (0, 1]")]
    InvalidRatio,
}

/// Db descriptors per tile: per-tile data (corrections, widened or converted rows) lives in
/// the scratch, so images of any size match without allocation.
const TILE: usize = 256;

/// Largest supported dimension: keeps every integer intermediate inside `i32`.
pub const MAX_DIM: usize = 8192;

/// The prepared side of one query: descriptors laid out for the kernel, plus norms.
///
/// `Sync`: share one across the threads that match candidate images, each thread with
/// its own [`MatchScratch`].
#[derive(Clone, Debug)]
pub struct PreparedQuery {
    kind: DescriptorKind,
    dim: usize,
    kernel: Kernel,
    capacity: usize,
    count: usize,
    /// Integer kinds, VNNI: groups of 16 lanes x 4-byte chunks, each byte `^ 0x80`.
    /// Integer kinds, NEON: rows padded to 16-byte vectors. NEON dot product: groups of 4
    /// lanes x 4-byte chunks of the padded rows. I4 and I2, AVX2: groups of 8 lanes x 4-byte
    /// chunks, zero past `dim`. Integer kinds, scalar: the raw rows.
    bytes: Vec<u8>,
    /// Integer kinds but I4 and I2, AVX2: groups of 8 lanes x i16 pairs.
    wide: Vec<i16>,
    /// I4 and I2, AVX2: `offset * sum(q)` per lane (see [`DescriptorKind::code_form`]).
    code_offsets: Vec<i32>,
    /// F16: scalar rows of f32, or SIMD groups of lanes x dimensions.
    floats: Vec<f32>,
    /// Integer kinds: `|q|^2` per query (0 for padding lanes).
    norms: Vec<i32>,
}

/// The kernel that will really run for `kind` at `dim` when `requested` is asked for.
fn effective_kernel(requested: Kernel, kind: DescriptorKind, dim: usize) -> Kernel {
    let kernel = requested.resolve();
    if dim == 0 {
        return Kernel::Scalar;
    }
    // AMX runs integer kinds of `dim % 64 == 0`: everything else is VNNI's.
    let kernel = if kernel == Kernel::Amx && !(kind.is_integer() && dim.is_multiple_of(64)) {
        Kernel::Avx512Vnni
    } else {
        kernel
    };
    if kind.is_integer() && kernel == Kernel::Avx512Vnni && !dim.is_multiple_of(4) {
        return Kernel::Avx2.resolve();
    }
    kernel
}

impl PreparedQuery {
    /// Buffers for up to `max_query_features` descriptors of `dim` elements of `kind`,
    /// run by `kernel` (downgraded to what the CPU and `dim` support, see
    /// [`PreparedQuery::kernel`]).
    ///
    /// Panics if `dim > MAX_DIM` (a configuration error).
    pub fn new(max_query_features: usize, dim: usize, kind: DescriptorKind, kernel: Kernel) -> Self {
        assert!(dim <= MAX_DIM, "descriptor dimension {dim} exceeds {MAX_DIM}");
        let kernel = effective_kernel(kernel, kind, dim);
        let lanes = match_lanes(kernel);
        let padded = max_query_features.div_ceil(lanes) * lanes;
        let (mut bytes, mut wide, mut floats, mut norms) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut code_offsets = Vec::new();
        match (kind.is_integer(), kernel) {
            _ if kind.matched_as_codes(kernel) => {
                bytes = vec![0; padded * dim.div_ceil(4) * 4];
                code_offsets = vec![0; padded];
            }
            (true, Kernel::Avx2) => wide = vec![0; padded * dim.div_ceil(2) * 2],
            (true, Kernel::Neon | Kernel::NeonDotprod) => bytes = vec![0; padded * neon_row_bytes(dim)],
            (true, _) => bytes = vec![0; padded * dim],
            (false, _) => floats = vec![0.0; padded * dim],
        }
        if kind.is_integer() {
            norms = vec![0; padded];
        }
        Self { kind, dim, kernel, capacity: max_query_features, count: 0, bytes, wide, code_offsets, floats, norms }
    }

    /// The kernel that runs (the requested one, downgraded if the CPU lacks it, or for
    /// integer kinds with `dim % 4 != 0`, from VNNI to AVX2).
    pub fn kernel(&self) -> Kernel {
        self.kernel
    }

    /// Descriptor kind.
    pub fn kind(&self) -> DescriptorKind {
        self.kind
    }

    /// Elements per descriptor.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Descriptors currently prepared.
    pub fn count(&self) -> usize {
        self.count
    }

    /// Maximum descriptors.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Heap bytes held.
    pub fn workspace_bytes(&self) -> usize {
        self.bytes.capacity()
            + self.wide.capacity() * 2
            + (self.code_offsets.capacity() + self.floats.capacity() + self.norms.capacity()) * 4
    }

    fn lanes(&self) -> usize {
        match_lanes(self.kernel)
    }

    fn groups(&self) -> usize {
        self.count.div_ceil(self.lanes())
    }

    /// Prepares `count` query descriptors (`descriptors` row-major, `count * dim *
    /// element_size` bytes). Does not allocate.
    pub fn set(&mut self, descriptors: &[u8], count: usize) -> Result<(), MatchError> {
        if count > self.capacity {
            return Err(MatchError::CapacityExceeded { requested: count, capacity: self.capacity });
        }
        check_len(descriptors, count, self.kind.query_row_bytes(self.dim))?;
        self.count = count;
        let dim = self.dim;
        let lanes = self.lanes();
        let padded = self.groups() * lanes;
        if self.kind.is_integer() {
            let signed = self.kind.is_signed();
            let value = |byte: u8| {
                if signed { i32::from(byte as i8) } else { i32::from(byte) }
            };
            for (i, norm) in self.norms.iter_mut().enumerate() {
                *norm = match descriptors.get(i * dim..(i + 1) * dim) {
                    Some(row) if i < count => row.iter().map(|&b| value(b) * value(b)).sum(),
                    _ => 0,
                };
            }
            match self.kernel {
                Kernel::Scalar => self.bytes[..count * dim].copy_from_slice(descriptors),
                Kernel::Avx512Vnni | Kernel::Amx => {
                    // Group g, chunk k: 64 bytes = 16 lanes x 4 bytes, flipped by 0x80 (U8:
                    // x - 128 as i8; I8: x + 128 as u8). Padding lanes hold 0x80.
                    let chunks = dim / 4;
                    for i in 0..padded {
                        let (group, lane) = (i / lanes, i % lanes);
                        for k in 0..chunks {
                            let at = (group * chunks + k) * 64 + lane * 4;
                            for b in 0..4 {
                                let raw = if i < count { descriptors[i * dim + 4 * k + b] } else { 0 };
                                self.bytes[at + b] = raw ^ 0x80;
                            }
                        }
                    }
                }
                Kernel::Neon => {
                    // Rows of `row16` bytes, zero past `dim`; padding rows zero.
                    let row16 = neon_row_bytes(dim);
                    for (i, row) in self.bytes.chunks_exact_mut(row16).take(padded).enumerate() {
                        let raw = if i < count { &descriptors[i * dim..(i + 1) * dim] } else { &[][..] };
                        row[..raw.len()].copy_from_slice(raw);
                        row[raw.len()..].fill(0);
                    }
                }
                Kernel::NeonDotprod => {
                    // Group g, chunk k: 16 bytes = 4 lanes x 4 bytes of the padded rows.
                    let chunks = neon_row_bytes(dim) / 4;
                    for i in 0..padded {
                        let (group, lane) = (i / lanes, i % lanes);
                        for k in 0..chunks {
                            let at = (group * chunks + k) * 16 + lane * 4;
                            for b in 0..4 {
                                let e = 4 * k + b;
                                self.bytes[at + b] = if i < count && e < dim { descriptors[i * dim + e] } else { 0 };
                            }
                        }
                    }
                }
                Kernel::Avx2 if self.kind.matched_as_codes(self.kernel) => {
                    // Group g, chunk k: 32 bytes = 8 lanes x 4 bytes, zero past `dim`.
                    let quads = dim.div_ceil(4);
                    let offset = self.kind.code_form().map_or(0, |form| form.offset);
                    for i in 0..padded {
                        let (group, lane) = (i / lanes, i % lanes);
                        let row = if i < count { &descriptors[i * dim..(i + 1) * dim] } else { &[][..] };
                        for e in 0..quads * 4 {
                            self.bytes[(group * quads + e / 4) * 32 + lane * 4 + e % 4] = row.get(e).map_or(0, |&b| b);
                        }
                        self.code_offsets[i] = offset * row.iter().map(|&b| i32::from(b as i8)).sum::<i32>();
                    }
                }
                Kernel::Avx2 => {
                    // Group g, pair k: 16 i16 = 8 lanes x (x[2k], x[2k+1]), zero past `dim`.
                    let pairs = dim.div_ceil(2);
                    for i in 0..padded {
                        let (group, lane) = (i / lanes, i % lanes);
                        for e in 0..pairs * 2 {
                            let at = (group * pairs + e / 2) * 16 + lane * 2 + e % 2;
                            let raw = if i < count && e < dim { descriptors[i * dim + e] } else { 0 };
                            self.wide[at] = if signed { i16::from(raw as i8) } else { i16::from(raw) };
                        }
                    }
                }
            }
        } else {
            for i in 0..padded {
                let (group, lane) = (i / lanes, i % lanes);
                for k in 0..dim {
                    let value = if i < count {
                        let at = 2 * (i * dim + k);
                        f16_to_f32(u16::from_le_bytes([descriptors[at], descriptors[at + 1]]))
                    } else {
                        0.0
                    };
                    let at = if self.kernel == Kernel::Scalar { i * dim + k } else { (group * dim + k) * lanes + lane };
                    self.floats[at] = value;
                }
            }
        }
        Ok(())
    }
}

/// Per-thread state of matching one prepared query against db images.
#[derive(Clone, Debug)]
pub struct MatchScratch {
    kind: DescriptorKind,
    dim: usize,
    kernel: Kernel,
    capacity: usize,
    best1: Vec<i32>,
    best2: Vec<i32>,
    best1_f32: Vec<f32>,
    best2_f32: Vec<f32>,
    index1: Vec<u32>,
    corrections: Vec<i32>,
    tile_wide: Vec<i16>,
    /// NEON integer kernels with `dim % 16 != 0`: the tile's rows padded to 16-byte vectors.
    tile_padded: Vec<u8>,
    /// I4, I2: the tile's rows spread to int8, or to their codes (AVX2: `dim.div_ceil(4) *
    /// 4` bytes per row).
    tile_unpacked: Vec<u8>,
    tile_f32: Vec<f32>,
}

impl MatchScratch {
    /// Scratch for matching queries shaped like `query` (same capacity, dimension, kind and
    /// kernel).
    pub fn for_query(query: &PreparedQuery) -> Self {
        let lanes = query.lanes();
        let padded = query.capacity.div_ceil(lanes) * lanes;
        let dim = query.dim;
        let integer = query.kind.is_integer();
        let int_len = if integer { padded } else { 0 };
        let f32_len = if integer { 0 } else { padded };
        Self {
            kind: query.kind,
            dim,
            kernel: query.kernel,
            capacity: query.capacity,
            best1: vec![0; int_len],
            best2: vec![0; int_len],
            best1_f32: vec![0.0; f32_len],
            best2_f32: vec![0.0; f32_len],
            index1: vec![0; padded],
            corrections: vec![0; if integer { TILE } else { 0 }],
            tile_wide: if integer && query.kernel == Kernel::Avx2 && !query.kind.matched_as_codes(query.kernel) {
                vec![0; TILE * dim.div_ceil(2) * 2]
            } else {
                Vec::new()
            },
            tile_padded: if integer && is_neon(query.kernel) && !dim.is_multiple_of(16) {
                vec![0; TILE * neon_row_bytes(dim)]
            } else {
                Vec::new()
            },
            tile_unpacked: if query.kind.is_packed() { vec![0; TILE * dim.div_ceil(4) * 4] } else { Vec::new() },
            tile_f32: if integer { Vec::new() } else { vec![0.0; TILE * dim] },
        }
    }

    /// Heap bytes held.
    pub fn workspace_bytes(&self) -> usize {
        (self.best1.capacity() + self.best2.capacity() + self.corrections.capacity()) * 4
            + (self.best1_f32.capacity() + self.best2_f32.capacity() + self.index1.capacity()) * 4
            + self.tile_wide.capacity() * 2
            + self.tile_padded.capacity()
            + self.tile_unpacked.capacity()
            + self.tile_f32.capacity() * 4
    }

    /// 2-NN + ratio test of every prepared query descriptor against the `count` descriptors
    /// of one db image (`db` row-major, `count * dim * element_size` bytes, any alignment).
    ///
    /// Accepted matches go to the front of `out`, sorted by query index; those beyond
    /// `out.len()` are dropped and counted. `ratio` must be in `(0, 1]`. Does not allocate.
    pub fn match_image(
        &mut self,
        query: &PreparedQuery,
        db: &[u8],
        count: usize,
        ratio: f32,
        out: &mut [RatioMatch],
    ) -> Result<MatchSummary, MatchError> {
        self.match_image_prefetching(query, db, count, ratio, out, &[])
    }

    /// [`MatchScratch::match_image`], pulling the start of `next_db` (the descriptors the
    /// caller will match next, any slice) into the cache during the last tile, so that the
    /// next call does not start on cold memory. The hint never changes a result.
    pub fn match_image_prefetching(
        &mut self,
        query: &PreparedQuery,
        db: &[u8],
        count: usize,
        ratio: f32,
        out: &mut [RatioMatch],
        next_db: &[u8],
    ) -> Result<MatchSummary, MatchError> {
        if query.dim != self.dim {
            return Err(MatchError::DimensionMismatch { expected: query.dim, got: self.dim });
        }
        if query.kind != self.kind || query.kernel != self.kernel || query.capacity != self.capacity {
            return Err(MatchError::ScratchMismatch);
        }
        let ratio = RatioThreshold::new(ratio)?;
        if count > i32::MAX as usize {
            return Err(MatchError::CapacityExceeded { requested: count, capacity: i32::MAX as usize });
        }
        check_len(db, count, self.kind.row_bytes(self.dim))?;
        if count < 2 || query.count == 0 {
            return Ok(MatchSummary::default());
        }
        let lanes = query.lanes();
        let padded = query.groups() * lanes;
        self.index1[..padded].fill(0);
        if self.kind.is_integer() {
            self.best1[..padded].fill(i32::MIN);
            self.best2[..padded].fill(i32::MIN);
            self.match_integer(query, db, next_db);
        } else {
            self.best1_f32[..padded].fill(f32::INFINITY);
            self.best2_f32[..padded].fill(f32::INFINITY);
            self.match_f16(query, db, count);
        }
        Ok(self.collect(query, ratio, out))
    }

    fn match_integer(&mut self, query: &PreparedQuery, db: &[u8], next_db: &[u8]) {
        let dim = self.dim;
        let signed = self.kind.is_signed();
        let pairs = dim.div_ceil(2);
        // U8: a.b = acc + 128 sum(b); I8: a.b = acc - 128 sum(b); AVX2, NEON: a.b = acc.
        let sum_factor = match self.kernel {
            Kernel::Avx512Vnni | Kernel::Amx if signed => 256,
            Kernel::Avx512Vnni | Kernel::Amx => -256,
            _ => 0,
        };
        #[cfg(target_arch = "x86_64")]
        if self.kind.matched_as_codes(self.kernel) {
            self.match_codes(query, db);
            return;
        }
        let packed = simd::packs_best(self.kernel, dim);
        let tile_bytes = TILE * self.kind.row_bytes(dim);
        let tiles = db.len().div_ceil(tile_bytes.max(1));
        for (tile_index, stored) in db.chunks(tile_bytes).enumerate() {
            let tile_count = stored.len() / self.kind.row_bytes(dim).max(1);
            let first_index = (tile_index * TILE) as u32;
            let rows = if self.kind.is_packed() {
                unpack(self.kind, stored, dim, &mut self.tile_unpacked[..tile_count * dim]);
                &self.tile_unpacked[..tile_count * dim]
            } else {
                stored
            };
            if self.kernel == Kernel::Scalar {
                let mut best = BestInt { best1: &mut self.best1, best2: &mut self.best2, index1: &mut self.index1 };
                scalar::match_integer(
                    &query.bytes[..query.count * dim],
                    &query.norms,
                    dim,
                    signed,
                    rows,
                    first_index,
                    &mut best,
                );
                continue;
            }
            simd::row_corrections(self.kernel, rows, dim, signed, sum_factor, &mut self.corrections[..tile_count]);
            if packed {
                simd::pack_corrections(first_index, &mut self.corrections[..tile_count]);
            }
            if self.kernel == Kernel::Avx2 {
                for (wide, row) in self.tile_wide.chunks_exact_mut(pairs * 2).zip(rows.chunks_exact(dim)) {
                    for (w, &b) in wide.iter_mut().zip(row) {
                        *w = if signed { i16::from(b as i8) } else { i16::from(b) };
                    }
                }
            }
            // NEON: rows of whole 16-byte vectors; the padding bytes stay zero.
            let padded_rows = !self.tile_padded.is_empty();
            if padded_rows {
                let row16 = neon_row_bytes(dim);
                for (padded, row) in self.tile_padded.chunks_exact_mut(row16).zip(rows.chunks_exact(dim)) {
                    padded[..dim].copy_from_slice(row);
                }
            }
            // While this tile runs, pull the next one (or the next image's first) into L2.
            let prefetch =
                if tile_index + 1 < tiles { db.get((tile_index + 1) * tile_bytes..).unwrap_or(&[]) } else { next_db };
            let tile = IntTile {
                raw_rows: if padded_rows { &self.tile_padded[..tile_count * neon_row_bytes(dim)] } else { rows },
                i16_rows: &self.tile_wide,
                count: tile_count,
                corrections: &self.corrections,
                first_index,
                db_signed: signed,
                packed,
                prefetch: &prefetch[..prefetch.len().min(tile_bytes)],
            };
            let mut best = BestInt { best1: &mut self.best1, best2: &mut self.best2, index1: &mut self.index1 };
            simd::int_tile(self.kernel, &query.bytes, &query.wide, query.groups(), dim, &tile, &mut best);
        }
        if packed {
            let mut best = BestInt { best1: &mut self.best1, best2: &mut self.best2, index1: &mut self.index1 };
            simd::unpack_best(&mut best, query.groups() * query.lanes());
        }
    }

    /// I4 and I2 on AVX2: each tile spread to its codes, which the kernel multiplies.
    #[cfg(target_arch = "x86_64")]
    fn match_codes(&mut self, query: &PreparedQuery, db: &[u8]) {
        let dim = self.dim;
        let quads = dim.div_ceil(4);
        let Some(form) = self.kind.code_form() else { unreachable!("only packed kinds have codes") };
        let row_bytes = self.kind.row_bytes(dim);
        for (tile_index, stored) in db.chunks(TILE * row_bytes).enumerate() {
            let tile_count = stored.len() / row_bytes;
            let codes = &mut self.tile_unpacked[..tile_count * quads * 4];
            spread_codes(self.kind, stored, dim, codes);
            packed_corrections(self.kind, stored, dim, &mut self.corrections[..tile_count]);
            let tile = simd::CodeTile {
                codes,
                count: tile_count,
                max_code: form.max_code,
                shift: form.shift,
                corrections: &self.corrections,
                first_index: (tile_index * TILE) as u32,
            };
            let mut best = BestInt { best1: &mut self.best1, best2: &mut self.best2, index1: &mut self.index1 };
            simd::code_tile(&query.bytes, &query.code_offsets, query.groups(), quads, &tile, &mut best);
        }
    }

    fn match_f16(&mut self, query: &PreparedQuery, db: &[u8], count: usize) {
        let dim = self.dim;
        for (tile_index, rows) in db.chunks(TILE * dim * 2).enumerate() {
            let tile_count = rows.len() / (dim * 2);
            f16_bytes_to_f32(rows, &mut self.tile_f32[..rows.len() / 2]);
            let first_index = (tile_index * TILE) as u32;
            let tile = &self.tile_f32[..tile_count * dim];
            let mut best = BestF32 { best1: &mut self.best1_f32, best2: &mut self.best2_f32, index1: &mut self.index1 };
            if self.kernel == Kernel::Scalar {
                scalar::match_f32(&query.floats[..query.count * dim], dim, tile, first_index, &mut best);
            } else {
                let tile = F32Tile { rows: tile, count: tile_count, first_index };
                simd::f32_tile(self.kernel, &query.floats, query.groups(), dim, &tile, &mut best);
            }
        }
        debug_assert_eq!(db.len() / (dim * 2), count);
    }

    fn collect(&self, query: &PreparedQuery, ratio: RatioThreshold, out: &mut [RatioMatch]) -> MatchSummary {
        let mut summary = MatchSummary::default();
        for i in 0..query.count {
            let accepted = if self.kind.is_integer() {
                let (b1, b2) = (self.best1[i], self.best2[i]);
                if b2 == i32::MIN {
                    None
                } else {
                    // dist = |q|^2 - score, exact and non-negative.
                    let norm = i64::from(query.norms[i]);
                    let d1 = (norm - i64::from(b1)) as u64;
                    let d2 = (norm - i64::from(b2)) as u64;
                    ratio.accepts(Exact::integer(d1), Exact::integer(d2)).then_some(d1 as f32)
                }
            } else {
                let (d1, d2) = (self.best1_f32[i], self.best2_f32[i]);
                (d2.is_finite() && ratio.accepts(Exact::float(d1), Exact::float(d2))).then_some(d1)
            };
            if let Some(dist_sq) = accepted {
                let found = RatioMatch { query: i as u32, db: self.index1[i], dist_sq };
                match out.get_mut(summary.written) {
                    Some(slot) => {
                        *slot = found;
                        summary.written += 1;
                    }
                    None => summary.dropped += 1,
                }
            }
        }
        summary
    }
}

/// One prepared query and one scratch: the single-threaded matcher.
#[derive(Clone, Debug)]
pub struct Matcher {
    query: PreparedQuery,
    scratch: MatchScratch,
}

impl Matcher {
    /// A matcher for up to `max_query_features` descriptors of `dim` elements of `kind`; all
    /// buffers are allocated here. `kernel` is downgraded to what the CPU and `dim` support.
    ///
    /// Panics if `dim > MAX_DIM`.
    pub fn new(max_query_features: usize, dim: usize, kind: DescriptorKind, kernel: Kernel) -> Self {
        let query = PreparedQuery::new(max_query_features, dim, kind, kernel);
        let scratch = MatchScratch::for_query(&query);
        Self { query, scratch }
    }

    /// The kernel that runs.
    pub fn kernel(&self) -> Kernel {
        self.query.kernel
    }

    /// Heap bytes held (prepared query + scratch).
    pub fn workspace_bytes(&self) -> usize {
        self.query.workspace_bytes() + self.scratch.workspace_bytes()
    }

    /// Prepares the query descriptors (see [`PreparedQuery::set`]).
    pub fn set_query(&mut self, descriptors: &[u8], count: usize) -> Result<(), MatchError> {
        self.query.set(descriptors, count)
    }

    /// The prepared query, to share with other threads' [`MatchScratch`]es.
    pub fn prepared(&self) -> &PreparedQuery {
        &self.query
    }

    /// 2-NN + ratio test against one db image (see [`MatchScratch::match_image`]).
    pub fn match_image(
        &mut self,
        db: &[u8],
        count: usize,
        ratio: f32,
        out: &mut [RatioMatch],
    ) -> Result<MatchSummary, MatchError> {
        self.scratch.match_image(&self.query, db, count, ratio, out)
    }
}

/// The aarch64 kernels, whose integer layouts use rows padded to 16-byte vectors.
fn is_neon(kernel: Kernel) -> bool {
    matches!(kernel, Kernel::Neon | Kernel::NeonDotprod)
}

/// `bytes` must hold exactly `count` rows of `row_bytes`.
fn check_len(bytes: &[u8], count: usize, row_bytes: usize) -> Result<(), MatchError> {
    let expected = count.checked_mul(row_bytes);
    if expected != Some(bytes.len()) {
        return Err(MatchError::ByteLength { expected: expected.unwrap_or(usize::MAX), got: bytes.len() });
    }
    Ok(())
}

/// IEEE binary16 bits to f32 (exact: every half is an f32), by the `half` crate.
pub fn f16_to_f32(bits: u16) -> f32 {
    half::f16::from_bits(bits).to_f32()
}

/// Little-endian binary16 `bytes` to f32 in `out` (`out.len() == bytes.len() / 2`), exactly.
/// Batched through `half`, which uses the CPU's conversion instructions (F16C on x86-64,
/// fp16 on aarch64) where it has them: the tiles of an F16 map are converted once per
/// query and candidate.
pub fn f16_bytes_to_f32(bytes: &[u8], out: &mut [f32]) {
    use half::slice::HalfFloatSliceExt;
    assert_eq!(bytes.len(), out.len() * 2, "f16_bytes_to_f32: {} bytes for {} values", bytes.len(), out.len());
    match <[half::f16]>::ref_from_bytes(bytes) {
        // The map stores little-endian halves: on a little-endian CPU they are native.
        Ok(halves) if cfg!(target_endian = "little") => halves.convert_to_f32_slice(out),
        // Unaligned (a map held in a `Vec<u8>` may start anywhere) or big-endian.
        _ => {
            for (value, pair) in out.iter_mut().zip(bytes.chunks_exact(2)) {
                *value = f16_to_f32(u16::from_le_bytes([pair[0], pair[1]]));
            }
        }
    }
}

/// A non-negative value `mantissa * 2^exponent`, exactly.
#[derive(Clone, Copy, Debug)]
struct Exact {
    mantissa: u64,
    exponent: i32,
}

impl Exact {
    fn integer(value: u64) -> Self {
        Self { mantissa: value, exponent: 0 }
    }

    /// `value` must be finite and non-negative (distances are).
    fn float(value: f32) -> Self {
        let bits = value.abs().to_bits();
        let biased = (bits >> 23) as i32;
        let fraction = u64::from(bits & 0x7f_ffff);
        if biased == 0 {
            Self { mantissa: fraction, exponent: -149 }
        } else {
            Self { mantissa: fraction | 1 << 23, exponent: biased - 150 }
        }
    }
}

/// The ratio-test threshold `ratio` in `(0, 1]`, kept exact.
#[derive(Clone, Copy, Debug)]
struct RatioThreshold {
    ratio: Exact,
}

impl RatioThreshold {
    fn new(ratio: f32) -> Result<Self, MatchError> {
        if !(ratio > 0.0 && ratio <= 1.0) {
            return Err(MatchError::InvalidRatio);
        }
        Ok(Self { ratio: Exact::float(ratio) })
    }

    /// `d1 < ratio^2 * d2`, computed exactly (no rounding anywhere).
    fn accepts(self, d1: Exact, d2: Exact) -> bool {
        ratio_test_exact(d1, d2, self.ratio)
    }
}

/// Lowe's ratio test on squared distances, exactly: `d1_sq < ratio^2 * d2_sq` over the real
/// numbers the three `f32`s denote (no rounding of `ratio^2` or of the product). Returns
/// `false` for non-finite or negative inputs.
pub fn ratio_test(d1_sq: f32, d2_sq: f32, ratio: f32) -> bool {
    let valid = |x: f32| x.is_finite() && x >= 0.0;
    if !(valid(d1_sq) && valid(d2_sq) && valid(ratio)) {
        return false;
    }
    ratio_test_exact(Exact::float(d1_sq), Exact::float(d2_sq), Exact::float(ratio))
}

/// `d1 < r^2 * d2` with mantissas below `2^33` (d1, d2) and `2^24` (r).
fn ratio_test_exact(d1: Exact, d2: Exact, r: Exact) -> bool {
    let right = u128::from(r.mantissa) * u128::from(r.mantissa) * u128::from(d2.mantissa);
    let left = u128::from(d1.mantissa);
    if right == 0 {
        return false;
    }
    if left == 0 {
        return true;
    }
    // right < 2^81, left < 2^33.
    let shift = 2 * r.exponent + d2.exponent - d1.exponent;
    if shift >= 0 {
        shift >= 34 || left < right << shift
    } else {
        let shift = -shift;
        shift < 82 && left << shift < right
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ratio_test_is_exact_at_the_boundary() {
        // 0.9^2 = 0.81 is not an f32; exactly ratio^2 * 100 with ratio = f32(0.9).
        let r = 0.9f32;
        let exact = f64::from(r) * f64::from(r) * 100.0; // exact in f64 (48-bit product * 100)
        assert!(ratio_test(80.0, 100.0, r));
        assert!(!ratio_test(82.0, 100.0, r));
        assert_eq!(ratio_test(81.0, 100.0, r), 81.0 < exact);
        assert!(!ratio_test(5.0, 5.0, 1.0), "equal distances are rejected");
        assert!(ratio_test(0.0, 1e-30, 0.5));
        assert!(!ratio_test(0.0, 0.0, 0.9));
        assert!(!ratio_test(1.0, f32::INFINITY, 0.9));
        // Integers beyond f32 precision.
        let (d1, d2) = (Exact::integer((1 << 32) - 1), Exact::integer(1 << 32));
        assert!(ratio_test_exact(d1, d2, Exact::float(1.0)));
        assert!(!ratio_test_exact(d2, d1, Exact::float(1.0)));
    }

    #[test]
    fn ratio_test_matches_f64_where_f64_is_exact() {
        let mut rng = crate::rng::SplitMix64::new(7);
        for _ in 0..10_000 {
            let d1 = rng.below(1 << 20) as f32;
            let d2 = rng.below(1 << 20) as f32;
            let r = (rng.below(1 << 12) + 1) as f32 / 4096.0; // 12-bit mantissa: r^2 d2 exact
            let expected = f64::from(d1) < f64::from(r) * f64::from(r) * f64::from(d2);
            assert_eq!(ratio_test(d1, d2, r), expected, "{d1} {d2} {r}");
        }
    }

    #[test]
    fn f16_conversion() {
        assert_eq!(f16_to_f32(0x3c00), 1.0);
        assert_eq!(f16_to_f32(0xc000), -2.0);
        assert_eq!(f16_to_f32(0x7bff), 65504.0);
        assert_eq!(f16_to_f32(0x0001), 2f32.powi(-24));
        assert_eq!(f16_to_f32(0x8000).to_bits(), (-0.0f32).to_bits());
        assert_eq!(f16_to_f32(0x7c00), f32::INFINITY);
        assert!(f16_to_f32(0x7e00).is_nan());
        assert_eq!(f16_to_f32(0x3555), 0.333_251_95);
    }

    #[test]
    fn kernel_downgrades_for_odd_integer_dims() {
        assert_eq!(effective_kernel(Kernel::Avx512Vnni, DescriptorKind::U8, 0), Kernel::Scalar);
        let k = effective_kernel(Kernel::Avx512Vnni, DescriptorKind::U8, 130);
        assert!(k <= Kernel::Avx2);
        assert_eq!(effective_kernel(Kernel::Scalar, DescriptorKind::F16, 64), Kernel::Scalar);
    }
}
