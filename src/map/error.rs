//! Errors of the map reader and writer.

use std::path::PathBuf;

use thiserror::Error;

use super::layout::SectionKind;

/// Why a map could not be opened, verified or written. Every message ends with what to do.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum MapError {
    /// The file could not be opened or mapped.
    #[error("cannot read map file {}; check the path and its permissions", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// Writing the map failed.
    #[error("writing the map failed; check the destination's free space and permissions")]
    Write(#[source] std::io::Error),
    /// The file does not start with `SEMLOCMP`.
    #[error(
        "not a semloc map (first bytes {got:02x?}, expected \"SEMLOCMP\"); pass a file written by `map-tools pack`"
    )]
    BadMagic {
        /// The first eight bytes found (zero-padded when the file is shorter).
        got: [u8; 8],
    },
    /// The major version is not the one this build reads.
    #[error(
        "map format major version {got} is not supported (this build reads version {expected}); re-generate the map with this release's `map-tools pack`"
    )]
    Version {
        /// The major version this build reads.
        expected: u16,
        /// The file's major version.
        got: u16,
    },
    /// The file is shorter than its header or table says.
    #[error(
        "map file is truncated: {len} bytes, but at least {needed} are needed; the copy is incomplete, copy it again or re-generate the map with `map-tools pack`"
    )]
    Truncated {
        /// Bytes needed.
        needed: u64,
        /// Bytes present.
        len: u64,
    },
    /// The file is longer than its header says.
    #[error(
        "map file has {len} bytes but its header says {header}; the file was appended to or damaged, re-generate the map with `map-tools pack`"
    )]
    TrailingBytes {
        /// Length from the header.
        header: u64,
        /// Actual length.
        len: u64,
    },
    /// The header lists more sections than any valid file has.
    #[error(
        "map header lists {count} sections (at most {max} allowed); the header is damaged, re-generate the map with `map-tools pack`"
    )]
    TooManySections {
        /// Sections listed.
        count: u64,
        /// The limit.
        max: u64,
    },
    /// The CRC-32 of the header and section table does not match.
    #[error(
        "map header checksum mismatch (stored {expected:#010x}, computed {got:#010x}); the file is damaged, re-generate the map with `map-tools pack`"
    )]
    HeaderChecksum {
        /// Stored CRC.
        expected: u32,
        /// Computed CRC.
        got: u32,
    },
    /// A section lies (partly) outside the file.
    #[error(
        "section {kind} at offset {offset} with length {length} lies outside the file ({file_len} bytes); the file is damaged, re-generate the map with `map-tools pack`"
    )]
    SectionOutOfBounds {
        /// The section.
        kind: SectionKind,
        /// Its offset.
        offset: u64,
        /// Its length.
        length: u64,
        /// The file's length.
        file_len: u64,
    },
    /// A section does not start on a 64-byte boundary.
    #[error(
        "section {kind} starts at offset {offset}, not a multiple of 64; the file is damaged, re-generate the map with `map-tools pack`"
    )]
    SectionMisaligned {
        /// The section.
        kind: SectionKind,
        /// Its offset.
        offset: u64,
    },
    /// Sections overlap, overlap the table, or are not in ascending offset order.
    #[error(
        "section {kind} overlaps the section table or an earlier section; the file is damaged, re-generate the map with `map-tools pack`"
    )]
    SectionOverlap {
        /// The section.
        kind: SectionKind,
    },
    /// The same section kind is listed twice.
    #[error("section {kind} is listed twice; the file is damaged, re-generate the map with `map-tools pack`")]
    DuplicateSection {
        /// The section.
        kind: SectionKind,
    },
    /// A section's size, count or element size disagrees with the format or with META.
    #[error(
        "section {kind}: {what} is {got}, expected {expected}; the file is damaged or inconsistent, re-generate the map with `map-tools pack`"
    )]
    SectionSize {
        /// The section.
        kind: SectionKind,
        /// Which quantity (`"element size"`, `"count"`, `"length"`).
        what: &'static str,
        /// The value the format or META requires.
        expected: u64,
        /// The value found.
        got: u64,
    },
    /// A required section is absent.
    #[error("required section {kind} is missing; re-generate the map with `map-tools pack`")]
    MissingSection {
        /// The section.
        kind: SectionKind,
    },
    /// A section's bytes do not match its CRC-32.
    #[error(
        "section {kind} checksum mismatch (stored {expected:#010x}, computed {got:#010x}); the file is damaged, re-generate the map with `map-tools pack`"
    )]
    SectionChecksum {
        /// The section.
        kind: SectionKind,
        /// Stored CRC.
        expected: u32,
        /// Computed CRC.
        got: u32,
    },
    /// A byte between sections (or after the table) is not zero.
    #[error("non-zero padding byte at offset {offset}; the file is damaged, re-generate the map with `map-tools pack`")]
    NonZeroPadding {
        /// Offset of the first non-zero byte.
        offset: u64,
    },
    /// META names a descriptor storage kind this build does not know.
    #[error(
        "unknown descriptor kind {got} in META (known: 0 = u8, 1 = f16, 2 = i8); re-generate the map with `map-tools pack`"
    )]
    DescriptorKind {
        /// The stored code.
        got: u32,
    },
    /// A record is inconsistent with the rest of the map (found by `verify`).
    #[error("section {kind}, record {index}: {what}; the file is damaged, re-generate the map with `map-tools pack`")]
    BadRecord {
        /// The section.
        kind: SectionKind,
        /// Index of the record.
        index: u64,
        /// What is wrong.
        what: &'static str,
    },
    /// Some other structural inconsistency.
    #[error("corrupt map: {what}; re-generate the map with `map-tools pack`")]
    Corrupt {
        /// What is wrong.
        what: &'static str,
    },
    /// The writer was given inconsistent contents (a bug in the caller).
    #[error("cannot write map: {what}")]
    InvalidContents {
        /// What is inconsistent.
        what: &'static str,
    },
}
