//! Fuzz target: like `map_from_bytes`, but the input's checksums are recomputed first
//! (every in-bounds section's CRC in the table, then the header CRC), as a buggy writer
//! that checksums its own garbage would. Random mutations almost never survive the CRCs,
//! so without this the structural checks behind them (offsets, sizes, counts against META)
//! and `verify`'s deep record checks would hardly be reached.

#![no_main]

use libfuzzer_sys::fuzz_target;
use semloc::map::Map;

#[path = "../walk.rs"]
mod walk;

/// Header and table layout (docs/map-format.md): section_count at 12, header_crc32 at 24,
/// a 64-byte header, then 40-byte entries with offset at 8, length at 16, crc32 at 36.
const HEADER_SIZE: usize = 64;
const ENTRY_SIZE: usize = 40;
const MAX_SECTIONS: usize = 64;

fn le_u64(bytes: &[u8], at: usize) -> Option<u64> {
    Some(u64::from_le_bytes(bytes.get(at..at + 8)?.try_into().ok()?))
}

fn reseal(bytes: &mut [u8]) {
    let Some(count) = bytes
        .get(12..16)
        .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    else {
        return;
    };
    let count = (count as usize).min(MAX_SECTIONS);
    let table_end = (HEADER_SIZE + count * ENTRY_SIZE).min(bytes.len());
    let entries = table_end.saturating_sub(HEADER_SIZE) / ENTRY_SIZE;
    for i in 0..entries {
        let entry = HEADER_SIZE + i * ENTRY_SIZE;
        let (Some(offset), Some(length)) = (le_u64(bytes, entry + 8), le_u64(bytes, entry + 16))
        else {
            continue;
        };
        let range = usize::try_from(offset)
            .ok()
            .zip(usize::try_from(length).ok());
        let Some(body) = range.and_then(|(o, l)| bytes.get(o..o.checked_add(l)?)) else {
            continue;
        };
        let crc = crc32fast::hash(body);
        bytes[entry + 36..entry + 40].copy_from_slice(&crc.to_le_bytes());
    }
    if bytes.len() < HEADER_SIZE {
        return;
    }
    bytes[24..28].fill(0);
    let mut hasher = crc32fast::Hasher::new();
    hasher.update(&bytes[..HEADER_SIZE]);
    hasher.update(&bytes[HEADER_SIZE..table_end]);
    let crc = hasher.finalize();
    bytes[24..28].copy_from_slice(&crc.to_le_bytes());
}

fuzz_target!(|data: &[u8]| {
    let mut bytes = data.to_vec();
    reseal(&mut bytes);
    let Ok(map) = Map::from_bytes(&bytes[..]) else {
        return;
    };
    walk::exercise(&map);
});
