//! Shared fixture of the localizer tests: the `tiny` world of `map-tools synth`, packed,
//! with its queries loaded, generated once per test binary in a temporary folder, or in the
//! folder named by the environment variable `SEMLOC_TINY_DIR` (see [`tiny`]).

#![allow(dead_code)]

use std::path::PathBuf;
use std::sync::OnceLock;

use map_tools::localize::{LoadedQuery, QuerySources, load_queries};
use map_tools::synth::{Size, SynthConfig, generate_and_write};
use semloc::map::{Map, MappedFile};
use semloc::pipeline::Query;

/// The tiny world: dataset folder, packed map and loaded queries.
pub struct Tiny {
    /// Keeps the temporary folder alive (none under `SEMLOC_TINY_DIR`).
    _dir: Option<tempfile::TempDir>,
    /// The dataset folder.
    pub data: PathBuf,
    /// The packed map file.
    pub map_path: PathBuf,
    /// The queries, with labels and global descriptors.
    pub queries: Vec<LoadedQuery>,
}

/// The tiny world (seed 1), built on first use in a temporary folder.
///
/// With `SEMLOC_TINY_DIR=DIR`, the world lives in `DIR` (`DIR/data`, `DIR/tiny.semloc`):
/// generated there if `DIR/tiny.semloc` does not exist yet, reused as it is otherwise. The
/// emulated aarch64 runs of `.ci/aarch64` reuse the world one native run generated (maps are
/// built offline on x86-64 workstations, so this is also the vehicle's situation); a folder
/// kept across changes to `map-tools synth` or `pack` goes stale, so give each run a new one.
pub fn tiny() -> &'static Tiny {
    static TINY: OnceLock<Tiny> = OnceLock::new();
    TINY.get_or_init(|| {
        let (dir, root) = match std::env::var_os("SEMLOC_TINY_DIR") {
            Some(root) => (None, PathBuf::from(root)),
            None => {
                let dir = tempfile::tempdir().expect("temporary folder");
                let root = dir.path().to_path_buf();
                (Some(dir), root)
            }
        };
        let data = root.join("data");
        let map_path = root.join("tiny.semloc");
        if !map_path.exists() {
            generate_and_write(&SynthConfig::preset(Size::Tiny, 1), &data).expect("synth tiny");
            map_tools::cmd::pack::run(map_tools::cmd::pack::Args::for_dataset(&data, &map_path)).expect("pack tiny");
        }
        let map = Map::open(&map_path).expect("open tiny map");
        let queries = load_queries(&QuerySources::for_dataset(&data, true), &map).expect("load tiny queries");
        Tiny { _dir: dir, data, map_path, queries }
    })
}

impl Tiny {
    /// Opens the map (memory-mapped).
    pub fn map(&self) -> Map<MappedFile> {
        Map::open(&self.map_path).expect("open tiny map")
    }

    /// Opens the tiny world packed with `pack --descriptors pca64-int4`, packed beside the
    /// map on first use. [`Tiny::queries`] fit it as they are: a compressed map takes the
    /// queries in their source encoding and projects them itself.
    pub fn compressed_map(&self) -> Map<MappedFile> {
        static PACKED: OnceLock<PathBuf> = OnceLock::new();
        let path = PACKED.get_or_init(|| {
            let path = self.map_path.with_file_name("tiny-pca64-int4.semloc");
            if !path.exists() {
                let mut args = map_tools::cmd::pack::Args::for_dataset(&self.data, &path);
                args.descriptors = map_tools::pack::DescriptorEncoding::Pca64Int4;
                map_tools::cmd::pack::run(args).expect("pack tiny with pca64-int4");
            }
            path
        });
        Map::open(path).expect("open the compressed tiny map")
    }
}

/// The localizer's view of a loaded query.
pub fn query(q: &LoadedQuery) -> Query<'_> {
    q.as_query()
}
