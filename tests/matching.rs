//! Matching and retrieval kernels: every SIMD path equals the scalar reference exactly, and
//! the scalar reference equals an independent brute-force computation.

use semloc::matching::{DescriptorKind, Kernel, MatchError, MatchScratch, Matcher, PreparedQuery, RatioMatch};
use semloc::retrieval::{Candidate, RetrievalError, Retriever};
use semloc::rng::SplitMix64;
use zerocopy::little_endian::F32;

const KINDS: [DescriptorKind; 3] = [DescriptorKind::U8, DescriptorKind::I8, DescriptorKind::F16];

/// Random descriptors; db rows are partly noisy copies of query rows so the ratio test
/// both accepts and rejects.
fn random_set(
    rng: &mut SplitMix64,
    kind: DescriptorKind,
    dim: usize,
    n_query: usize,
    n_db: usize,
) -> (Vec<u8>, Vec<u8>) {
    let elem = kind.section_element_size();
    let value = |rng: &mut SplitMix64| -> Vec<u8> {
        match kind {
            DescriptorKind::U8 | DescriptorKind::I8 => vec![rng.below(256) as u8],
            DescriptorKind::I4 | DescriptorKind::I2 => unreachable!("packed sets are made by packed_set"),
            DescriptorKind::F16 => {
                // Halves in [-2, 2) with a few exponents: 0x3c00 = 1.0 etc.
                let bits = 0x3000 + rng.below(0x1000) as u16;
                let bits = if rng.below(2) == 0 { bits } else { bits | 0x8000 };
                bits.to_le_bytes().to_vec()
            }
        }
    };
    let query: Vec<u8> = (0..n_query * dim).flat_map(|_| value(rng)).collect();
    let mut db: Vec<u8> = (0..n_db * dim).flat_map(|_| value(rng)).collect();
    for j in 0..n_db {
        if n_query > 0 && rng.below(2) == 0 {
            let q = rng.below(n_query as u32) as usize;
            let src = &query[q * dim * elem..(q + 1) * dim * elem];
            let dst = &mut db[j * dim * elem..(j + 1) * dim * elem];
            dst.copy_from_slice(src);
            // Perturb a few elements.
            for _ in 0..rng.below(4) {
                let at = rng.below(dim as u32) as usize * elem;
                dst[at] = dst[at].wrapping_add(rng.below(7) as u8);
            }
        }
    }
    (query, db)
}

/// One matching problem: query and db descriptors in `kind`'s encoding.
#[derive(Clone, Copy)]
struct Case<'a> {
    kind: DescriptorKind,
    dim: usize,
    query: &'a [u8],
    n_query: usize,
    db: &'a [u8],
    n_db: usize,
    ratio: f32,
}

fn run(kernel: Kernel, case: &Case<'_>) -> Vec<RatioMatch> {
    let Case { kind, dim, query, n_query, db, n_db, ratio } = *case;
    let mut matcher = Matcher::new(n_query.max(1) + 3, dim, kind, kernel);
    matcher.set_query(query, n_query).unwrap();
    let mut out = vec![RatioMatch::default(); n_query];
    let summary = matcher.match_image(db, n_db, ratio, &mut out).unwrap();
    assert_eq!(summary.dropped, 0);
    out.truncate(summary.written);
    out
}

/// Independent reference: all distances (exact i64 for integers; for F16 the documented
/// FMA chain), nearest by (distance, index), ratio test in exact integer arithmetic.
fn brute_force(
    kind: DescriptorKind,
    dim: usize,
    query: &[u8],
    n_query: usize,
    db: &[u8],
    n_db: usize,
    ratio: f32,
) -> Vec<RatioMatch> {
    let elem = kind.section_element_size();
    let value = |bytes: &[u8], i: usize| -> f64 {
        match kind {
            DescriptorKind::U8 => f64::from(bytes[i]),
            DescriptorKind::I8 => f64::from(bytes[i] as i8),
            DescriptorKind::F16 | DescriptorKind::I4 | DescriptorKind::I2 => unreachable!(),
        }
    };
    let half =
        |bytes: &[u8], i: usize| semloc::matching::f16_to_f32(u16::from_le_bytes([bytes[2 * i], bytes[2 * i + 1]]));
    let mut out = Vec::new();
    if n_db < 2 {
        return out;
    }
    for i in 0..n_query {
        let mut dists: Vec<(f64, usize)> = (0..n_db)
            .map(|j| {
                let d = match kind {
                    DescriptorKind::F16 => {
                        let mut acc = 0.0f32;
                        for k in 0..dim {
                            let diff = half(query, i * dim + k) - half(db, j * dim + k);
                            acc = diff.mul_add(diff, acc);
                        }
                        f64::from(acc)
                    }
                    _ => (0..dim)
                        .map(|k| {
                            let diff = value(query, i * dim + k) - value(db, j * dim + k);
                            diff * diff
                        })
                        .sum(),
                };
                (d, j)
            })
            .collect();
        dists.sort_by(|a, b| a.partial_cmp(b).unwrap());
        let (d1, j1) = dists[0];
        let d2 = dists[1].0;
        // ratio in [0.5, 1): ratio * 2^24 is an integer m; exact: d1 * 2^48 < m^2 d2,
        // with distances scaled to integers (F16 distances are multiples of 2^-48 here).
        let m = (f64::from(ratio) * 16_777_216.0) as u128;
        let scale = if kind == DescriptorKind::F16 { 2f64.powi(48) } else { 1.0 };
        let (a, b) = ((d1 * scale) as u128, (d2 * scale) as u128);
        assert_eq!(a as f64, d1 * scale, "reference distances must be exact");
        if (a << 48) < m * m * b {
            out.push(RatioMatch { query: i as u32, db: j1 as u32, dist_sq: d1 as f32 });
        }
    }
    let _ = elem;
    out
}

#[allow(clippy::too_many_arguments)] // the fields of a `Case`, as the tests spell them
fn assert_all_kernels_agree(
    kind: DescriptorKind,
    dim: usize,
    query: &[u8],
    n_query: usize,
    db: &[u8],
    n_db: usize,
    ratio: f32,
    context: &str,
) -> Vec<RatioMatch> {
    let case = Case { kind, dim, query, n_query, db, n_db, ratio };
    let reference = run(Kernel::Scalar, &case);
    for kernel in Kernel::available() {
        let got = run(kernel, &case);
        let same = got.len() == reference.len()
            && got
                .iter()
                .zip(&reference)
                .all(|(a, b)| a.query == b.query && a.db == b.db && a.dist_sq.to_bits() == b.dist_sq.to_bits());
        assert!(same, "{context}: {kernel:?} differs from scalar\n{got:?}\n{reference:?}");
    }
    reference
}

#[test]
fn simd_equals_scalar_and_brute_force_on_random_sets() {
    let mut rng = SplitMix64::new(11);
    let shapes = [
        (128, 70, 300), // > one tile of 256 db rows
        (128, 17, 7),
        (64, 33, 13),
        (64, 40, 50),  // AMX: a 32-row block, a 16-row block, 2 rows on VNNI
        (128, 16, 31), // AMX: one 16-row block, 15 rows on VNNI
        (36, 16, 2),
        (8, 65, 5),
        (30, 9, 11), // dim % 4 != 0: VNNI downgrades to AVX2
        (31, 5, 3),  // odd dim: padded i16 pairs
        (1, 20, 9),
    ];
    let (mut accepted, mut queries) = (0, 0);
    for kind in KINDS {
        for &(dim, n_query, n_db) in &shapes {
            let (query, db) = random_set(&mut rng, kind, dim, n_query, n_db);
            for ratio in [0.9f32, 0.75, 0.5] {
                let context = format!("{kind:?} dim {dim} nq {n_query} ndb {n_db} ratio {ratio}");
                let got = assert_all_kernels_agree(kind, dim, &query, n_query, &db, n_db, ratio, &context);
                let expected = brute_force(kind, dim, &query, n_query, &db, n_db, ratio);
                assert_eq!(got, expected, "{context}: scalar vs brute force");
                accepted += got.len();
                queries += n_query;
            }
        }
    }
    // The sets exercise both outcomes of the ratio test.
    assert!(accepted > queries / 10 && accepted < queries * 9 / 10, "{accepted} of {queries}");
    println!("kernels compared: {:?}", Kernel::available().collect::<Vec<_>>());
}

/// An int8 query set and an I4 or I2 db set (random bytes), and the db spread to int8 as
/// the format defines it: nibble `n` stands for `16 n`, element `2i` in the low nibble;
/// 2-bit code `c` for `32 (2c - 3)`, element `4i + j` in bits `2j..2j + 2`. Codes past
/// `dim` in a row's last byte are unused.
fn packed_set(
    rng: &mut SplitMix64,
    kind: DescriptorKind,
    dim: usize,
    n_query: usize,
    n_db: usize,
) -> (Vec<u8>, Vec<u8>, Vec<u8>) {
    let db: Vec<u8> = (0..n_db * kind.row_bytes(dim)).map(|_| rng.below(256) as u8).collect();
    let unpacked = spread_packed(kind, &db, dim);
    // Queries near some db rows (so the ratio test accepts some), the rest random.
    let mut query: Vec<u8> = (0..n_query * dim).map(|_| rng.below(256) as u8).collect();
    for q in query.chunks_exact_mut(dim) {
        if n_db > 0 && rng.below(2) == 0 {
            let j = rng.below(n_db as u32) as usize;
            for (v, &d) in q.iter_mut().zip(&unpacked[j * dim..(j + 1) * dim]) {
                *v = (d as i8).saturating_add(rng.below(9) as i8 - 4) as u8;
            }
        }
    }
    (query, db, unpacked)
}

/// I4 or I2 rows spread to int8 as the format defines them (see [`packed_set`]).
fn spread_packed(kind: DescriptorKind, db: &[u8], dim: usize) -> Vec<u8> {
    let spread = |b: u8| -> Vec<i8> {
        if kind == DescriptorKind::I4 {
            vec![((b & 0x0f) as i8) << 4, (b & 0xf0) as i8]
        } else {
            (0..4).map(|j| (32 * (2 * i32::from((b >> (2 * j)) & 3) - 3)) as i8).collect()
        }
    };
    db.chunks_exact(kind.row_bytes(dim))
        .flat_map(|row| row.iter().flat_map(|&b| spread(b)).take(dim).collect::<Vec<_>>())
        .map(|v| v as u8)
        .collect()
}

/// I4 and I2 at their extremes: the largest and smallest codes (I4 112 and -128, I2 96 and
/// -96) against int8 queries of -128 and 127, up to `MAX_DIM`, so that AVX2's code kernel
/// sums its i16 lanes to their bound before widening them. Every kernel equals scalar, and
/// the brute force on the int8 values.
#[test]
fn packed_extremes_agree() {
    let mut rng = SplitMix64::new(67);
    for (kind, max, min) in [(DescriptorKind::I4, 0x77u8, 0x88u8), (DescriptorKind::I2, 0xff, 0x00)] {
        for dim in [128, 64, 37, 30, 5, semloc::matching::MAX_DIM] {
            let row_bytes = kind.row_bytes(dim);
            let all = |v: u8| vec![v; row_bytes];
            let random = |rng: &mut SplitMix64| (0..row_bytes).map(|_| rng.below(256) as u8).collect::<Vec<_>>();
            let db = [all(max), all(min), random(&mut rng), all(max), random(&mut rng), all(min ^ 0x11)].concat();
            let n_db = db.len() / row_bytes;
            let unpacked = spread_packed(kind, &db, dim);
            let q = |v: u8| vec![v; dim];
            // -128 and 127, alternating, and the (random) third db row's int8 values, nudged.
            let mut near: Vec<u8> = unpacked[2 * dim..3 * dim].to_vec();
            near[0] = near[0].wrapping_sub(1);
            let alternating: Vec<u8> = (0..dim).map(|e| if e % 2 == 0 { 0x80 } else { 0x7f }).collect();
            let query = [q(0x80), q(0x7f), alternating, near, q(0)].concat();
            let n_query = query.len() / dim;
            for ratio in [1.0, 0.9] {
                let context = format!("{kind:?} dim {dim} extremes, ratio {ratio}");
                let got = assert_all_kernels_agree(kind, dim, &query, n_query, &db, n_db, ratio, &context);
                assert_eq!(
                    got,
                    brute_force(DescriptorKind::I8, dim, &query, n_query, &unpacked, n_db, ratio),
                    "{context}"
                );
                assert!(
                    got.iter().any(|m| m.query == 3 && m.db == 2),
                    "{context}: the nudged copy of row 2 matches it"
                );
            }
        }
    }
}

/// I4 and I2 codes: every kernel equals the scalar path, and matching the packed db equals
/// matching its int8 spread with I8, across tiles and odd dimensions.
#[test]
fn packed_codes_match_as_their_int8_values() {
    let mut rng = SplitMix64::new(31);
    let shapes = [(64, 70, 600), (128, 17, 7), (32, 33, 257), (31, 9, 11), (30, 9, 5), (1, 5, 3)];
    for kind in [DescriptorKind::I4, DescriptorKind::I2] {
        let (mut accepted, mut queries) = (0, 0);
        for &(dim, n_query, n_db) in &shapes {
            let (query, db, unpacked) = packed_set(&mut rng, kind, dim, n_query, n_db);
            let context = format!("{kind:?} dim {dim} nq {n_query} ndb {n_db}");
            let got = assert_all_kernels_agree(kind, dim, &query, n_query, &db, n_db, 0.9, &context);
            let as_int8 =
                assert_all_kernels_agree(DescriptorKind::I8, dim, &query, n_query, &unpacked, n_db, 0.9, &context);
            assert_eq!(got, as_int8, "{context}: codes vs their int8 spread");
            assert_eq!(got, brute_force(DescriptorKind::I8, dim, &query, n_query, &unpacked, n_db, 0.9), "{context}");
            accepted += got.len();
            queries += n_query;
        }
        assert!(accepted > 0 && accepted < queries, "{kind:?}: {accepted} of {queries}");
    }
    // An I4 db takes half a byte per element, an I2 db a quarter.
    let mut out = vec![RatioMatch::default(); 1];
    for (kind, bytes) in [(DescriptorKind::I4, 64), (DescriptorKind::I2, 32)] {
        let mut matcher = Matcher::new(4, 64, kind, Kernel::Scalar);
        matcher.set_query(&[0; 64], 1).unwrap();
        assert!(matcher.match_image(&vec![0; bytes], 2, 0.9, &mut out).is_ok());
        assert!(matches!(
            matcher.match_image(&vec![0; 2 * bytes], 2, 0.9, &mut out),
            Err(MatchError::ByteLength { .. })
        ));
    }
}

#[test]
fn large_image_crosses_tiles() {
    // 600 db rows = 2 full tiles + a partial one, 100 queries = several VNNI blocks of 64.
    let mut rng = SplitMix64::new(5);
    let (query, db) = random_set(&mut rng, DescriptorKind::U8, 128, 100, 600);
    let got = assert_all_kernels_agree(DescriptorKind::U8, 128, &query, 100, &db, 600, 0.9, "large");
    assert_eq!(got, brute_force(DescriptorKind::U8, 128, &query, 100, &db, 600, 0.9));
    assert!(!got.is_empty() && got.len() < 100, "ratio test both accepts and rejects");
}

/// Low-entropy descriptors (elements 0..=2) over three tiles: many db rows at exactly
/// the query's nearest distance and many one unit of squared distance apart, in every
/// position of a block and in different tiles. This is where the AVX-512 VNNI kernel's
/// packed scores must keep the order of the plain ones (scores one apart stay ordered when
/// packed), and where a tie must fail the ratio test whichever row it keeps. Every kernel
/// equals scalar and the brute force.
#[test]
fn near_ties_across_blocks_and_tiles_agree() {
    let mut rng = SplitMix64::new(71);
    for kind in [DescriptorKind::U8, DescriptorKind::I8] {
        for (dim, n_db) in [(16, 600), (32, 531), (128, 300)] {
            let n_query = 90;
            let low = |rng: &mut SplitMix64, n: usize| (0..n * dim).map(|_| rng.below(3) as u8).collect::<Vec<_>>();
            let (query, db) = (low(&mut rng, n_query), low(&mut rng, n_db));
            for ratio in [1.0f32, 0.99, 0.9] {
                let context = format!("{kind:?} dim {dim} ndb {n_db} near ties, ratio {ratio}");
                let got = assert_all_kernels_agree(kind, dim, &query, n_query, &db, n_db, ratio, &context);
                assert_eq!(got, brute_force(kind, dim, &query, n_query, &db, n_db, ratio), "{context}");
                if ratio == 1.0 {
                    // Ties (rejected) and near ties (accepted) both occur.
                    assert!(!got.is_empty() && got.len() < n_query, "{context}: {} accepted", got.len());
                }
            }
        }
    }
}

/// The register tiles of the SIMD kernels: runs of 1 to 4 query groups (16, 8 or 4 lanes
/// each, the last partly padding) against db blocks of 4 to 16 rows with every tail length,
/// and db counts around the 256-row tile boundary. Every kernel must equal the scalar path
/// exactly.
#[test]
fn tile_edge_sizes_agree() {
    let mut rng = SplitMix64::new(23);
    let dim = 32; // small rows keep the sweep fast; the tiling does not depend on dim
    // 1..=4 full or partial query groups of 16 (VNNI), 8 (AVX2) or 4 (NEON) lanes, and more
    // groups than one run (a run of 4 then a shorter one; 11, 12 and 27 queries end on a run
    // of 3 groups of 4 lanes).
    let query_counts = [1, 7, 11, 12, 15, 16, 17, 27, 31, 33, 40, 47, 48, 49, 63, 64, 65, 79, 80];
    for kind in KINDS {
        for &n_query in &query_counts {
            // Every tail length of every block width (up to 16), within one tile.
            for n_db in 2..=34 {
                let (query, db) = random_set(&mut rng, kind, dim, n_query, n_db);
                let context = format!("{kind:?} nq {n_query} ndb {n_db}");
                assert_all_kernels_agree(kind, dim, &query, n_query, &db, n_db, 0.9, &context);
            }
        }
        // Around the tile boundary: a tile that ends on a block, one that does not, and a
        // last tile of one row (no second neighbour inside it, but across tiles).
        for n_db in [250, 255, 256, 257, 262, 263, 511, 512, 513] {
            let n_query = 37;
            let (query, db) = random_set(&mut rng, kind, dim, n_query, n_db);
            let context = format!("{kind:?} nq {n_query} ndb {n_db}");
            let got = assert_all_kernels_agree(kind, dim, &query, n_query, &db, n_db, 0.9, &context);
            assert_eq!(got, brute_force(kind, dim, &query, n_query, &db, n_db, 0.9), "{context}");
        }
    }
}

/// The prefetch hint of `match_image_prefetching` never changes a result, whatever slice
/// it is given.
#[test]
fn prefetch_hint_does_not_change_results() {
    let mut rng = SplitMix64::new(29);
    let (query, db) = random_set(&mut rng, DescriptorKind::U8, 128, 50, 300);
    let (_, other) = random_set(&mut rng, DescriptorKind::U8, 128, 1, 700);
    for kernel in Kernel::available() {
        let mut prepared = PreparedQuery::new(64, 128, DescriptorKind::U8, kernel);
        prepared.set(&query, 50).unwrap();
        let mut scratch = MatchScratch::for_query(&prepared);
        let mut plain = vec![RatioMatch::default(); 50];
        let n = scratch.match_image(&prepared, &db, 300, 0.9, &mut plain).unwrap();
        for hint in [&other[..], &other[..5], &[][..], &db[..]] {
            let mut hinted = vec![RatioMatch::default(); 50];
            let m = scratch.match_image_prefetching(&prepared, &db, 300, 0.9, &mut hinted, hint).unwrap();
            assert_eq!((n, &plain), (m, &hinted), "{kernel:?}");
        }
    }
}

#[test]
fn adversarial_inputs_agree() {
    let dim = 128;
    for kind in [DescriptorKind::U8, DescriptorKind::I8] {
        // All 255, all 0, mixed extremes: the largest distances and the VNNI offsets (as I8:
        // -1, 0, -128 and 127).
        let all = |v: u8, n: usize| vec![v; n * dim];
        type Adversarial = (&'static str, Vec<u8>, usize, Vec<u8>, usize);
        let cases: Vec<Adversarial> = vec![
            ("all255 vs all0", all(255, 20), 20, [all(0, 3), all(255, 1)].concat(), 4),
            ("all0 vs all255", all(0, 20), 20, [all(255, 5), all(0, 1)].concat(), 6),
            (
                "extremes",
                [all(0, 9), all(255, 9), all(128, 9)].concat(),
                27,
                [all(255, 3), all(0, 3), all(127, 2)].concat(),
                8,
            ),
            ("duplicates (d1 == d2 rejected)", all(7, 5), 5, all(9, 10), 10),
            ("zero db", all(3, 5), 5, Vec::new(), 0),
            ("one db (no second neighbour)", all(3, 5), 5, all(3, 1), 1),
            ("two db", all(3, 17), 17, [all(3, 1), all(200, 1)].concat(), 2),
        ];
        for (name, query, nq, db, ndb) in cases {
            let got = assert_all_kernels_agree(kind, dim, &query, nq, &db, ndb, 0.9, name);
            assert_eq!(got, brute_force(kind, dim, &query, nq, &db, ndb, 0.9), "{kind:?} {name}");
            if name.starts_with("duplicates") || ndb < 2 {
                assert!(got.is_empty(), "{name}");
            }
        }
        // Ties at the nearest: the lower db index wins.
        let mut db = all(100, 6);
        db[3 * dim..4 * dim].fill(3);
        db[5 * dim..6 * dim].fill(3);
        let query = all(3, 1);
        let got = assert_all_kernels_agree(kind, dim, &query, 1, &db, 6, 0.9, "tie");
        assert!(got.is_empty(), "an exact tie makes d1 == d2");
        db[5 * dim] = 4;
        let got = assert_all_kernels_agree(kind, dim, &query, 1, &db, 6, 1.0, "near tie");
        assert_eq!(got, [RatioMatch { query: 0, db: 3, dist_sq: 0.0 }]);
    }
    // The extremes at the largest dimension: the largest integer accumulators of every
    // kernel (U8: 255 against 0; I8: -128 against 127, and -128 against itself); and at 512
    // and 516, the largest dimension whose scores the AVX-512 VNNI kernel packs and the
    // next one it matches, which it matches unpacked.
    for (kind, dim) in [DescriptorKind::U8, DescriptorKind::I8]
        .into_iter()
        .flat_map(|kind| [512, 516, semloc::matching::MAX_DIM].map(|dim| (kind, dim)))
    {
        let all = |v: u8, n: usize| vec![v; n * dim];
        let query = [all(0xff, 2), all(0x80, 2), all(0x7f, 1), all(0, 1)].concat();
        let db = [all(0, 2), all(0x7f, 1), all(0x80, 1), all(0xff, 1), all(0x81, 1)].concat();
        let context = format!("{kind:?} extremes at dim {dim}");
        let got = assert_all_kernels_agree(kind, dim, &query, 6, &db, 6, 1.0, &context);
        assert_eq!(got, brute_force(kind, dim, &query, 6, &db, 6, 1.0), "{context}");
    }
    // F16 extremes: the largest halves, subnormals (and their FMA underflows), signed zeros.
    // Distances up to 2^39 are beyond the brute force's exact ratio test: kernels vs scalar.
    let halves = [0x7bffu16, 0xfbff, 0x0001, 0x8001, 0x03ff, 0x0000, 0x8000, 0x3c00, 0x0400, 0x8400];
    let mut rng = SplitMix64::new(41);
    let mut pick = |n: usize| -> Vec<u8> {
        (0..n * 24).flat_map(|_| halves[rng.below(halves.len() as u32) as usize].to_le_bytes()).collect()
    };
    let (query, db) = (pick(13), pick(21));
    for ratio in [1.0, 0.9] {
        assert_all_kernels_agree(DescriptorKind::F16, 24, &query, 13, &db, 21, ratio, "f16 extremes");
    }
    // F16: infinities and NaNs never become a neighbour; all kernels agree.
    let mut rng = SplitMix64::new(3);
    let (query, mut db) = random_set(&mut rng, DescriptorKind::F16, 16, 20, 9);
    db[0..2].copy_from_slice(&0x7e00u16.to_le_bytes()); // NaN in row 0
    db[32..34].copy_from_slice(&0x7c00u16.to_le_bytes()); // +inf in row 1
    let got = assert_all_kernels_agree(DescriptorKind::F16, 16, &query, 20, &db, 9, 0.9, "f16 nan");
    assert!(got.iter().all(|m| m.db >= 2));
}

/// AMX's blocks of 16 and 32 db rows: repeated rows (equal distances within and across
/// blocks, and nearest and second nearest equal) and the extreme values, at one, several
/// and many 64-byte steps per block (dimensions 128 to 1,024). Every kernel equals scalar.
#[test]
fn repeated_and_extreme_rows_across_blocks_agree() {
    let mut rng = SplitMix64::new(57);
    for kind in [DescriptorKind::U8, DescriptorKind::I8] {
        for dim in [128, 320, 384, 1024] {
            let extremes: Vec<Vec<u8>> = [0u8, 0x7f, 0x80, 0xff].iter().map(|&v| vec![v; dim]).collect();
            let randoms: Vec<Vec<u8>> = (0..3).map(|_| (0..dim).map(|_| rng.below(256) as u8).collect()).collect();
            let distinct: Vec<&Vec<u8>> = extremes.iter().chain(&randoms).collect();
            // 80 rows: 2 blocks of 32, one of 16, and none left for VNNI, drawn from 7 rows.
            let db: Vec<u8> = (0..80).flat_map(|_| distinct[rng.below(7) as usize].clone()).collect();
            // Queries: the distinct rows themselves, and near copies of them.
            let mut query: Vec<u8> = distinct.iter().flat_map(|r| r.to_vec()).collect();
            for r in &distinct {
                let mut near = r.to_vec();
                near[rng.below(dim as u32) as usize] ^= 1;
                query.extend(near);
            }
            let n_query = query.len() / dim;
            for ratio in [1.0f32, 0.9] {
                let context = format!("{kind:?} dim {dim} repeated rows, ratio {ratio}");
                let got = assert_all_kernels_agree(kind, dim, &query, n_query, &db, 80, ratio, &context);
                assert!(got.is_empty(), "{context}: every nearest row is repeated, so d1 == d2");
            }
            // One row made unique: its query now has a nearest row and a distinct second.
            let mut db = db;
            let unique = 41;
            db[unique * dim..(unique + 1) * dim].copy_from_slice(&query[..dim]);
            db[unique * dim] = db[unique * dim].wrapping_add(1);
            query[..dim].copy_from_slice(&db[unique * dim..(unique + 1) * dim]);
            let context = format!("{kind:?} dim {dim} one unique row");
            let got = assert_all_kernels_agree(kind, dim, &query, n_query, &db, 80, 1.0, &context);
            assert!(got.iter().any(|m| m.query == 0 && m.db == unique as u32), "{context}: {got:?}");
        }
    }
}

#[test]
fn output_capacity_drops_and_counts_highest_queries() {
    let mut rng = SplitMix64::new(21);
    let dim = 32;
    let (query, db) = random_set(&mut rng, DescriptorKind::U8, dim, 40, 60);
    let case = Case { kind: DescriptorKind::U8, dim, query: &query, n_query: 40, db: &db, n_db: 60, ratio: 0.9 };
    let all = run(Kernel::detect(), &case);
    assert!(all.len() > 3);
    assert!(all.windows(2).all(|w| w[0].query < w[1].query), "sorted by query index");
    let mut matcher = Matcher::new(40, dim, DescriptorKind::U8, Kernel::detect());
    matcher.set_query(&query, 40).unwrap();
    let mut out = [RatioMatch::default(); 3];
    let summary = matcher.match_image(&db, 60, 0.9, &mut out).unwrap();
    assert_eq!((summary.written, summary.dropped), (3, all.len() - 3));
    assert_eq!(out[..], all[..3]);
}

#[test]
fn errors_not_panics() {
    let mut matcher = Matcher::new(4, 8, DescriptorKind::F16, Kernel::detect());
    assert_eq!(matcher.set_query(&[0; 10], 1), Err(MatchError::ByteLength { expected: 16, got: 10 }));
    assert_eq!(matcher.set_query(&[0; 80], 5), Err(MatchError::CapacityExceeded { requested: 5, capacity: 4 }));
    matcher.set_query(&[0; 32], 2).unwrap();
    let mut out = [RatioMatch::default(); 2];
    assert_eq!(matcher.match_image(&[0; 33], 2, 0.9, &mut out), Err(MatchError::ByteLength { expected: 32, got: 33 }));
    assert_eq!(
        matcher.match_image(&[0; 16], usize::MAX, 0.9, &mut out),
        Err(MatchError::CapacityExceeded { requested: usize::MAX, capacity: i32::MAX as usize })
    );
    for bad in [0.0, -0.5, 1.5, f32::NAN] {
        assert_eq!(matcher.match_image(&[0; 32], 2, bad, &mut out), Err(MatchError::InvalidRatio));
    }
    let query = PreparedQuery::new(4, 8, DescriptorKind::U8, Kernel::Scalar);
    let mut other = MatchScratch::for_query(&PreparedQuery::new(4, 16, DescriptorKind::U8, Kernel::Scalar));
    assert_eq!(
        other.match_image(&query, &[0; 16], 2, 0.9, &mut out),
        Err(MatchError::DimensionMismatch { expected: 8, got: 16 })
    );
    let mut other = MatchScratch::for_query(&PreparedQuery::new(4, 8, DescriptorKind::I8, Kernel::Scalar));
    assert_eq!(other.match_image(&query, &[0; 16], 2, 0.9, &mut out), Err(MatchError::ScratchMismatch));
}

#[test]
fn prepared_query_is_shared_across_threads() {
    let mut rng = SplitMix64::new(8);
    let dim = 128;
    let (query_bytes, _) = random_set(&mut rng, DescriptorKind::U8, dim, 50, 0);
    let images: Vec<Vec<u8>> = (0..4).map(|_| random_set(&mut rng, DescriptorKind::U8, dim, 50, 40).1).collect();
    let mut query = PreparedQuery::new(64, dim, DescriptorKind::U8, Kernel::detect());
    query.set(&query_bytes, 50).unwrap();
    let query = &query;
    let results: Vec<Vec<RatioMatch>> = std::thread::scope(|scope| {
        let handles: Vec<_> = images
            .iter()
            .map(|db| {
                scope.spawn(move || {
                    let mut scratch = MatchScratch::for_query(query);
                    let mut out = vec![RatioMatch::default(); 50];
                    let n = scratch.match_image(query, db, 40, 0.9, &mut out).unwrap().written;
                    out.truncate(n);
                    out
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for (db, got) in images.iter().zip(results) {
        assert_eq!(got, brute_force(DescriptorKind::U8, dim, &query_bytes, 50, db, 40, 0.9));
    }
}

// ------------------------------------------------------------------------ retrieval

fn unit_vectors(rng: &mut SplitMix64, n: usize, dim: usize) -> Vec<f32> {
    let mut v: Vec<f32> = (0..n * dim).map(|_| rng.normal() as f32).collect();
    for row in v.chunks_exact_mut(dim) {
        semloc::retrieval::normalize(row);
    }
    v
}

#[test]
fn top_k_equals_brute_force_and_is_bit_identical_across_kernels() {
    let mut rng = SplitMix64::new(99);
    // Tails (dim % 16) of 0, 5, 8, 13 and 3 elements, and a row shorter than one vector.
    for (n, dim, k) in [(1000, 256, 20), (300, 37, 5), (40, 16, 50), (7, 4096, 3), (513, 24, 1), (50, 29, 4), (9, 3, 2)]
    {
        let db_f32 = unit_vectors(&mut rng, n, dim);
        let db: Vec<F32> = db_f32.iter().map(|&v| F32::new(v)).collect();
        let query = unit_vectors(&mut rng, 1, dim);
        // Brute force: canonical scores, sorted by (score desc, image asc).
        let mut all: Vec<Candidate> = (0..n)
            .map(|i| Candidate { image: i as u32, score: semloc::retrieval::dot(&query, &db[i * dim..(i + 1) * dim]) })
            .collect();
        all.sort_by(|a, b| b.score.total_cmp(&a.score).then(a.image.cmp(&b.image)));
        all.truncate(k);
        for kernel in Kernel::available() {
            let mut retriever = Retriever::new(64, kernel);
            let got = retriever.top_k(&query, &db, dim, k).unwrap();
            assert_eq!(got.len(), k.min(n));
            for (g, e) in got.iter().zip(&all) {
                assert_eq!((g.image, g.score.to_bits()), (e.image, e.score.to_bits()), "{kernel:?} n {n} dim {dim}");
            }
        }
        // The canonical score is close to the f64 dot product.
        let best = &all[0];
        let row = &db_f32[best.image as usize * dim..][..dim];
        let exact: f64 = row.iter().zip(&query).map(|(a, b)| f64::from(*a) * f64::from(*b)).sum();
        assert!((f64::from(best.score) - exact).abs() < 1e-5);
    }
}

#[test]
fn top_k_ties_prefer_lower_image_and_errors() {
    let dim = 8;
    let row = |v: f32| vec![F32::new(v); dim];
    let db: Vec<F32> = [row(0.1), row(0.3), row(0.3), row(0.2), row(0.3)].concat();
    let query = vec![1.0f32; dim];
    for kernel in Kernel::available() {
        let mut retriever = Retriever::new(4, kernel);
        let got: Vec<u32> = retriever.top_k(&query, &db, dim, 3).unwrap().iter().map(|c| c.image).collect();
        assert_eq!(got, [1, 2, 4]);
        assert_eq!(retriever.top_k(&query, &db, dim, 0).unwrap().len(), 0);
        assert_eq!(
            retriever.top_k(&query, &db, dim, 5),
            Err(RetrievalError::CapacityExceeded { requested: 5, capacity: 4 })
        );
        assert_eq!(
            retriever.top_k(&query[..7], &db, dim, 2),
            Err(RetrievalError::DimensionMismatch { expected: 8, got: 7 })
        );
        assert_eq!(
            retriever.top_k(&query, &db[..39], dim, 2),
            Err(RetrievalError::LengthMismatch { expected: 8, got: 39 })
        );
        let mut bad = db.clone();
        bad[3 * dim + 2] = F32::new(f32::INFINITY);
        assert_eq!(retriever.top_k(&query, &bad, dim, 2), Err(RetrievalError::NonFiniteDescriptor { image: 3 }));
        let mut bad_query = query.clone();
        bad_query[0] = f32::NAN;
        assert_eq!(retriever.top_k(&bad_query, &db, dim, 2), Err(RetrievalError::NonFiniteQuery));
    }
}

#[test]
fn forced_scalar_detection_and_kernel_resolution() {
    assert!(Kernel::Scalar.is_supported());
    assert!(Kernel::detect().is_supported());
    assert!(Kernel::available().any(|k| k == Kernel::Scalar));
    for kernel in Kernel::ALL {
        assert!(kernel.resolve() <= kernel && kernel.resolve().is_supported());
    }
}
