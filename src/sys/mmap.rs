//! Memory mapping of map files.

use std::fs::File;
use std::path::Path;

/// A read-only memory map of a whole file. Dereferences (through `AsRef<[u8]>`) to the
/// file's bytes; an empty file maps to an empty slice.
///
/// Contract: the file must not be modified or truncated while it is mapped (the map
/// writer replaces files by atomic rename, which leaves existing maps of the old file
/// intact).
pub struct MappedFile {
    mmap: memmap2::Mmap,
}

impl MappedFile {
    /// Maps `path` read-only.
    pub(crate) fn open(path: &Path) -> std::io::Result<Self> {
        let file = File::open(path)?;
        // SAFETY: `Mmap::map` is unsafe because the mapped bytes change (or the process
        // gets SIGBUS) if another process writes or truncates the file while it is mapped;
        // Rust's aliasing rules for `&[u8]` would then be violated. semloc never writes a
        // map file in place: `map-tools pack` writes a temporary file and renames it over
        // the destination, so a mapped file's inode keeps its bytes until it is unmapped.
        // Modifying a map file in place while it is in use is outside the contract
        // documented on `MappedFile` and `Map::open`. Every byte read from the map is
        // treated as untrusted input (bounds-checked, checksummed by `verify`), so no
        // other invariant depends on the contents.
        let mmap = unsafe { memmap2::Mmap::map(&file)? };
        Ok(Self { mmap })
    }

    /// Length of the mapping in bytes.
    pub fn len(&self) -> usize {
        self.mmap.len()
    }

    /// Whether the file is empty.
    pub fn is_empty(&self) -> bool {
        self.mmap.is_empty()
    }
}

impl AsRef<[u8]> for MappedFile {
    fn as_ref(&self) -> &[u8] {
        &self.mmap
    }
}

impl std::fmt::Debug for MappedFile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MappedFile").field("len", &self.mmap.len()).finish()
    }
}
