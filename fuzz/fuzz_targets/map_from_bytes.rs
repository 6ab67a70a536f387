//! Fuzz target: arbitrary bytes through `Map::from_bytes`, then, when the map opened,
//! `verify`, `section_report` and every accessor over every index. The property: no
//! panic, no out-of-bounds access (the target is built with AddressSanitizer), and no
//! allocation proportional to a value read from the file (run with `-rss_limit_mb=512`
//! and `-malloc_limit_mb=64`: the largest legitimate allocation is the section table,
//! at most 64 entries).
//!
//! Run: see `docs/RELIABILITY.md` (`fuzz/make_corpus.sh` builds the seed corpus).

#![no_main]

use libfuzzer_sys::fuzz_target;
use semloc::map::Map;

#[path = "../walk.rs"]
mod walk;

fuzz_target!(|data: &[u8]| {
    let Ok(map) = Map::from_bytes(data) else {
        return;
    };
    walk::exercise(&map);
});
