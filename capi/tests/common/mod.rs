//! Shared by the ABI tests: the library's sources (the crate builds no rlib, whose
//! `libsemloc.rlib` would collide with the runtime crate's, so the tests compile the same
//! sources as a module and call the `extern "C"` functions directly), the tiny world of
//! `map-tools synth`, packed, and safe wrappers over the C calls.

#![allow(dead_code)]

#[path = "../../src/lib.rs"]
pub mod capi;

use std::ffi::CString;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use capi::config::semloc_config;
use capi::error::semloc_status;
use capi::localizer::semloc_localizer;
use capi::map::semloc_map;
use capi::query::{semloc_prior, semloc_query};
use capi::result::{semloc_candidate, semloc_pose, semloc_result};
use capi::tracker::{semloc_track_info, semloc_tracker, semloc_tracker_options};
use map_tools::localize::{LoadedQuery, QuerySources, load_queries};
use map_tools::synth::{Size, SynthConfig, generate_and_write};
use runtime::map::Map;

/// The tiny world: dataset folder, packed map and loaded queries.
pub struct Tiny {
    _dir: tempfile::TempDir,
    /// The dataset folder.
    pub data: PathBuf,
    /// The packed map file.
    pub map_path: PathBuf,
    /// The queries, with labels and global descriptors.
    pub queries: Vec<LoadedQuery>,
}

/// The tiny world (seed 1), built on first use.
pub fn tiny() -> &'static Tiny {
    static TINY: OnceLock<Tiny> = OnceLock::new();
    TINY.get_or_init(|| {
        let dir = tempfile::tempdir().expect("temporary folder");
        let data = dir.path().join("data");
        generate_and_write(&SynthConfig::preset(Size::Tiny, 1), &data).expect("synth tiny");
        let map_path = dir.path().join("tiny.semloc");
        map_tools::cmd::pack::run(map_tools::cmd::pack::Args::for_dataset(&data, &map_path)).expect("pack tiny");
        let map = Map::open(&map_path).expect("open tiny map");
        let queries = load_queries(&QuerySources::for_dataset(&data, true), &map).expect("load tiny queries");
        Tiny { _dir: dir, data, map_path, queries }
    })
}

impl Tiny {
    /// The tiny world packed with compressed descriptors (`pack --descriptors pca64-int4`),
    /// built on first use: the localizer projects each query's descriptors into its code.
    pub fn compressed_map_path(&self) -> &'static Path {
        static PACKED: OnceLock<PathBuf> = OnceLock::new();
        PACKED.get_or_init(|| {
            let path = self.map_path.with_file_name("tiny-pca64-int4.semloc");
            let mut args = map_tools::cmd::pack::Args::for_dataset(&self.data, &path);
            args.descriptors = map_tools::pack::DescriptorEncoding::Pca64Int4;
            map_tools::cmd::pack::run(args).expect("pack tiny with pca64-int4");
            path
        })
    }
}

/// A failed call: its status and the thread's last error.
pub type Failed = (semloc_status, String);

/// The calling thread's last error.
pub fn last_error() -> String {
    let mut buf = vec![0u8; 4096];
    // SAFETY: `buf` is writable for its length.
    let len = unsafe { capi::semloc_last_error(buf.as_mut_ptr().cast(), buf.len()) };
    assert!(len < buf.len(), "message of {len} bytes");
    String::from_utf8(buf[..len].to_vec()).expect("UTF-8 message")
}

/// `Ok` for `SEMLOC_OK`, else the status with the last error.
pub fn check(status: semloc_status) -> Result<(), Failed> {
    match status {
        semloc_status::SEMLOC_OK => Ok(()),
        other => Err((other, last_error())),
    }
}

/// A map handle, freed on drop.
pub struct MapHandle(*mut semloc_map);

// SAFETY: the header's rule, which these tests check: a map handle may be used from any
// number of threads at once (the Rust side is an `Arc<Map<MappedFile>>`, `Send + Sync`).
unsafe impl Send for MapHandle {}
// SAFETY: as above.
unsafe impl Sync for MapHandle {}

impl MapHandle {
    /// `semloc_map_open(path, flags)`.
    pub fn open(path: &Path, flags: u32) -> Result<Self, Failed> {
        let path = CString::new(path.as_os_str().as_encoded_bytes()).expect("no NUL in the path");
        let mut map = std::ptr::null_mut();
        // SAFETY: a NUL-terminated path and a writable out pointer.
        check(unsafe { capi::semloc_map_open(path.as_ptr(), flags, &mut map) })?;
        assert!(!map.is_null());
        Ok(Self(map))
    }

    /// The handle.
    pub fn ptr(&self) -> *const semloc_map {
        self.0
    }
}

impl Drop for MapHandle {
    fn drop(&mut self) {
        // SAFETY: a live handle, freed once.
        unsafe { capi::semloc_map_free(self.0) };
    }
}

/// A localizer handle, freed on drop; `&mut self` keeps it on one thread at a time.
pub struct LocalizerHandle(*mut semloc_localizer);

// SAFETY: the header's rule: a localizer may move between threads, it must not be used
// by two at once, which `&mut self` on `localize` ensures.
unsafe impl Send for LocalizerHandle {}

impl LocalizerHandle {
    /// `semloc_localizer_new(map, config)`.
    pub fn new(map: &MapHandle, config: &semloc_config) -> Result<Self, Failed> {
        let mut localizer = std::ptr::null_mut();
        // SAFETY: a live map handle, a config, a writable out pointer.
        check(unsafe { capi::semloc_localizer_new(map.ptr(), config, &mut localizer) })?;
        assert!(!localizer.is_null());
        Ok(Self(localizer))
    }

    /// The handle.
    pub fn ptr(&mut self) -> *mut semloc_localizer {
        self.0
    }

    /// `semloc_localize`, the candidates into `candidates`.
    pub fn localize(
        &mut self,
        query: &semloc_query,
        candidates: &mut [semloc_candidate],
    ) -> Result<semloc_result, Failed> {
        let mut out = semloc_result::empty(candidates.as_mut_ptr(), candidates.len());
        // SAFETY: a live handle used by this thread only, a query whose buffers live
        // (`CQuery`), a result whose candidate buffer is writable for its capacity.
        check(unsafe { capi::semloc_localize(self.0, query, &mut out) })?;
        Ok(out)
    }
}

impl Drop for LocalizerHandle {
    fn drop(&mut self) {
        // SAFETY: a live handle, freed once.
        unsafe { capi::semloc_localizer_free(self.0) };
    }
}

/// A tracker handle, freed on drop; `&mut self` keeps it on one thread at a time.
pub struct TrackerHandle(*mut semloc_tracker);

// SAFETY: as for `LocalizerHandle`.
unsafe impl Send for TrackerHandle {}

impl TrackerHandle {
    /// `semloc_tracker_new(map, config, options)` (`options` None: NULL, the defaults).
    pub fn new(
        map: &MapHandle,
        config: &semloc_config,
        options: Option<&semloc_tracker_options>,
    ) -> Result<Self, Failed> {
        let options = options.map_or(std::ptr::null(), |o| o as *const semloc_tracker_options);
        let mut tracker = std::ptr::null_mut();
        // SAFETY: a live map handle, a config, NULL or options, a writable out pointer.
        check(unsafe { capi::semloc_tracker_new(map.ptr(), config, options, &mut tracker) })?;
        assert!(!tracker.is_null());
        Ok(Self(tracker))
    }

    /// The handle.
    pub fn ptr(&mut self) -> *mut semloc_tracker {
        self.0
    }

    /// `semloc_track`, the candidates into `candidates`.
    pub fn track(
        &mut self,
        query: &semloc_query,
        odometry: Option<&semloc_pose>,
        candidates: &mut [semloc_candidate],
    ) -> Result<(semloc_result, semloc_track_info), Failed> {
        let odometry = odometry.map_or(std::ptr::null(), |o| o as *const semloc_pose);
        let mut out = semloc_result::empty(candidates.as_mut_ptr(), candidates.len());
        let mut info = semloc_track_info::default();
        // SAFETY: a live handle used by this thread only, a query whose buffers live, NULL or
        // a pose, a result whose candidate buffer is writable for its capacity, an info.
        check(unsafe { capi::semloc_track(self.0, query, odometry, &mut out, &mut info) })?;
        Ok((out, info))
    }

    /// `semloc_tracker_reset`.
    pub fn reset(&mut self) {
        // SAFETY: a live handle used by this thread only.
        check(unsafe { capi::semloc_tracker_reset(self.0) }).expect("reset a live tracker");
    }
}

impl Drop for TrackerHandle {
    fn drop(&mut self) {
        // SAFETY: a live handle, freed once.
        unsafe { capi::semloc_tracker_free(self.0) };
    }
}

/// The tiny world's drives: per query, in the order of `Tiny::queries`, the odometry step
/// from the query just before it in that order (None at a drive's first frame), as
/// `map-tools localize --sequence` chains them.
pub fn tiny_odometry() -> Vec<Option<semloc_pose>> {
    let tiny = tiny();
    let steps = map_tools::localize::priors::odometry_by_target(&tiny.data.join("odometry.txt")).expect("odometry");
    let names: Vec<&str> = tiny.queries.iter().map(|q| q.name.as_str()).collect();
    (0..names.len())
        .map(|i| {
            let previous = i.checked_sub(1).map(|p| names[p]);
            steps.get(names[i]).filter(|(from, _)| Some(from.as_str()) == previous).map(|(_, m)| m.into())
        })
        .collect()
}

/// The default configuration, through `semloc_config_default`.
pub fn default_config() -> semloc_config {
    let mut config = std::mem::MaybeUninit::<semloc_config>::uninit();
    // SAFETY: writable for a `semloc_config`.
    check(unsafe { capi::semloc_config_default(config.as_mut_ptr()) }).expect("default config");
    // SAFETY: `semloc_config_default` returned SEMLOC_OK, so it wrote the whole struct.
    unsafe { config.assume_init() }
}

/// One query's buffers as a C caller holds them, with the label image rows `padding`
/// bytes longer than its width (0: packed).
pub struct CQuery {
    pub query: LoadedQuery,
    params: Vec<f64>,
    labels: Vec<u8>,
    stride: u32,
    pub prior: Option<semloc_prior>,
}

impl CQuery {
    pub fn new(query: &LoadedQuery, padding: u32) -> Self {
        let params = query.camera.params().to_vec();
        let (labels, stride) = match &query.labels {
            None => (Vec::new(), 0),
            Some(l) => {
                let stride = l.width + padding;
                let mut padded = vec![0xEE; (stride * l.height) as usize];
                for (row, src) in l.data.chunks_exact(l.width as usize).enumerate() {
                    let at = row * stride as usize;
                    padded[at..at + l.width as usize].copy_from_slice(src);
                }
                (padded, stride)
            }
        };
        Self { query: query.clone(), params, labels, stride, prior: None }
    }

    /// The `semloc_query` pointing at these buffers.
    pub fn c(&self) -> semloc_query {
        let q = &self.query;
        let (label_width, label_height) = q.labels.as_ref().map_or((0, 0), |l| (l.width, l.height));
        let global = q.global.as_deref().unwrap_or(&[]);
        let candidates = q.candidates.as_deref();
        semloc_query {
            camera_model: q.camera.model as u32,
            width: q.camera.width,
            height: q.camera.height,
            camera_params: self.params.as_ptr(),
            num_camera_params: self.params.len(),
            keypoints: q.keypoints.as_ptr().cast::<f32>(),
            num_keypoints: q.keypoints.len(),
            descriptors: q.descriptors.as_ptr(),
            descriptors_len: q.descriptors.len(),
            global: if q.global.is_some() { global.as_ptr() } else { std::ptr::null() },
            global_len: global.len(),
            candidates: candidates.map_or(std::ptr::null(), <[u32]>::as_ptr),
            num_candidates: candidates.map_or(0, <[u32]>::len),
            labels: if self.labels.is_empty() { std::ptr::null() } else { self.labels.as_ptr() },
            labels_len: self.labels.len(),
            label_width,
            label_height,
            label_stride: self.stride,
            prior: self.prior.as_ref().map_or(std::ptr::null(), |p| p as *const semloc_prior),
        }
    }
}

/// A position prior with isotropic standard deviation `sigma` (map units).
pub fn position_prior(centre: [f64; 3], sigma: f64) -> semloc_prior {
    let s2 = sigma * sigma;
    semloc_prior {
        position: centre,
        covariance: [s2, 0.0, 0.0, 0.0, s2, 0.0, 0.0, 0.0, s2],
        has_rotation: 0,
        rotation_wxyz: [1.0, 0.0, 0.0, 0.0],
        rotation_sigma_rad: 0.0,
    }
}
