//! The C ABI, called as C calls it: results equal the runtime's, every bad input gets its
//! status and its message, a panic becomes `SEMLOC_PANIC`, and localizers over one shared
//! map run on several threads with the single-threaded results.

mod common;

use std::ffi::{CStr, CString};

use common::capi as c;
use common::capi::boundary::testing::panic_next_call;
use common::capi::config::{SEMLOC_DAY_MIN_CONFIDENCE, SEMLOC_MODE_PLAIN, SEMLOC_SECOND_LOOK_ALWAYS, semloc_config};
use common::capi::error::semloc_status::{self, *};
use common::capi::map::{SEMLOC_DESCRIPTOR_U8, SEMLOC_MAP_VERIFY, semloc_map_info};
use common::capi::pose_text::SEMLOC_POSE_TEXT_MAX;
use common::capi::query::semloc_query;
use common::capi::result::{semloc_candidate, semloc_outcome, semloc_pose, semloc_result};
use common::{CQuery, Failed, LocalizerHandle, MapHandle, check, default_config, last_error, position_prior, tiny};
use runtime::QueryError;
use runtime::geometry::CameraError;
use runtime::map::{ExampleMap, Map};
use runtime::pipeline::{Localizer, Status};

/// The status and message of a call expected to fail.
fn failed<T>(result: Result<T, Failed>) -> Failed {
    match result {
        Ok(_) => panic!("the call succeeded"),
        Err(f) => f,
    }
}

fn map() -> MapHandle {
    MapHandle::open(&tiny().map_path, 0).expect("open the tiny map")
}

fn localizer(map: &MapHandle, threads: u32) -> LocalizerHandle {
    let mut config = default_config();
    config.threads = threads;
    LocalizerHandle::new(map, &config).expect("localizer")
}

/// The poses' bits, or None.
fn bits(pose: &semloc_pose) -> [u64; 7] {
    let [qw, qx, qy, qz] = pose.quat_wxyz;
    let [tx, ty, tz] = pose.translation;
    [qw, qx, qy, qz, tx, ty, tz].map(f64::to_bits)
}

#[test]
fn versions_and_status_names() {
    // SAFETY: static strings.
    let version = unsafe { CStr::from_ptr(c::semloc_version()) };
    assert_eq!(version.to_str().unwrap(), env!("CARGO_PKG_VERSION"));
    assert_eq!(c::semloc_abi_version(), c::SEMLOC_ABI_VERSION);
    let name = |s: u32| {
        // SAFETY: static strings.
        unsafe { CStr::from_ptr(c::semloc_status_name(s)) }.to_str().unwrap().to_owned()
    };
    assert_eq!(name(0), "SEMLOC_OK");
    assert_eq!(name(SEMLOC_MAP_VERSION as u32), "SEMLOC_MAP_VERSION");
    assert_eq!(name(SEMLOC_PANIC as u32), "SEMLOC_PANIC");
    assert_eq!(name(7), "SEMLOC_UNKNOWN_STATUS");
    assert_eq!(name(u32::MAX), "SEMLOC_UNKNOWN_STATUS");
}

#[test]
fn results_through_the_abi_equal_the_runtimes() {
    let tiny = tiny();
    // The default map and configuration; plain mode with the second look at a rejected pose
    // (on tiny, at the day threshold, it takes plain mode's night poses back to the right
    // copy); a compressed map, whose queries are projected into its code.
    let default = default_config();
    let mut second_look = default_config();
    second_look.mode = SEMLOC_MODE_PLAIN;
    second_look.second_mode_retry = SEMLOC_SECOND_LOOK_ALWAYS;
    second_look.min_confidence = SEMLOC_DAY_MIN_CONFIDENCE;
    let cases = [
        ("default", tiny.map_path.as_path(), default),
        ("plain with the second look", tiny.map_path.as_path(), second_look),
        ("pca64-int4", tiny.compressed_map_path(), default),
    ];
    for (case, path, config) in cases {
        let map = MapHandle::open(path, 0).unwrap();
        let (runtime_config, _) = config.runtime_config().unwrap();
        let rust_map = std::sync::Arc::new(Map::open(path).unwrap());
        let compressed = rust_map.descriptor_projection().is_some();
        let mut rust = Localizer::new(rust_map, runtime_config).unwrap();
        let mut capi = LocalizerHandle::new(&map, &config).unwrap();
        let mut candidates = vec![semloc_candidate::default(); 64];
        let (mut localized, mut from_second_mode, mut projection_us) = (0, 0, 0);
        for q in &tiny.queries {
            let expected = rust.localize(&q.as_query()).unwrap();
            // Packed label rows (read in place) and padded ones (copied into the handle's buffer).
            for padding in [0, 5] {
                let cq = CQuery::new(q, padding);
                let got = capi.localize(&cq.c(), &mut candidates).unwrap();
                let outcome = match expected.status {
                    Status::Localized => semloc_outcome::SEMLOC_LOCALIZED,
                    Status::Rejected(_) => semloc_outcome::SEMLOC_REJECTED,
                    Status::NotLocalized => semloc_outcome::SEMLOC_NOT_LOCALIZED,
                };
                let what = format!("{case}, {}", q.name);
                assert_eq!(got.outcome, outcome, "{what}");
                assert_eq!(got.has_pose, expected.pose.is_some());
                if let Some(p) = expected.pose {
                    assert_eq!(bits(&got.pose), bits(&(&p).into()), "{what}");
                    assert!(got.pose.quat_wxyz[0] >= 0.0);
                    localized += 1;
                }
                assert_eq!(got.has_estimate, expected.estimate.is_some());
                assert_eq!(got.confidence.to_bits(), expected.confidence.to_bits());
                assert_eq!(got.from_second_mode, expected.from_second_mode, "{what}");
                from_second_mode += usize::from(got.from_second_mode);
                assert_eq!(got.inliers, expected.inliers);
                assert_eq!(got.degraded, expected.degraded);
                assert_eq!(got.has_covariance, expected.covariance.is_some());
                if let Some(cov) = expected.covariance {
                    assert_eq!(got.covariance[6 * 2 + 4], cov.matrix[2][4]);
                    assert_eq!(got.covariance[35], cov.matrix[5][5]);
                }
                assert_eq!(got.total_candidates, expected.candidates.len());
                assert_eq!(got.num_candidates, expected.candidates.len().min(64));
                for (c, e) in candidates.iter().zip(&expected.candidates) {
                    assert_eq!((c.image, c.retrieval_score.to_bits()), (e.image, e.retrieval_score.to_bits()));
                    assert_eq!((c.semantic_score, c.inliers), (e.semantic_score, e.inliers));
                }
                let t = &got.timings;
                assert!(t.total_us >= t.retrieval_us);
                // The projection is part of the candidate phase, and only a compressed map has one.
                assert!(t.projection_us <= t.candidates_wall_us, "{what}");
                if !compressed {
                    assert_eq!(t.projection_us, 0, "{what}");
                }
                projection_us += t.projection_us;
                assert!(!got.prior.had_prior);
            }
        }
        assert!(localized > 0, "{case}: the tiny world localizes");
        // Hundreds of descriptors, each 64 x 128 products: far more than a microsecond a query.
        assert_eq!(projection_us > 0, compressed, "{case}: {projection_us} us of projection");
        // Plain mode takes the second look only when asked to.
        if config.mode == SEMLOC_MODE_PLAIN {
            let second_looks = config.second_mode_retry == SEMLOC_SECOND_LOOK_ALWAYS;
            assert_eq!(from_second_mode > 0, second_looks, "{case}: {from_second_mode} poses from the second mode");
        }
    }
}

#[test]
fn the_candidates_are_cut_at_the_callers_capacity() {
    let tiny = tiny();
    let map = map();
    let mut loc = localizer(&map, 1);
    let cq = CQuery::new(&tiny.queries[0], 0);
    let mut all = vec![semloc_candidate::default(); 128];
    let full = loc.localize(&cq.c(), &mut all).unwrap();
    assert!(full.total_candidates > 3);
    let mut three = [semloc_candidate::default(); 3];
    let cut = loc.localize(&cq.c(), &mut three).unwrap();
    assert_eq!((cut.num_candidates, cut.total_candidates), (3, full.total_candidates));
    assert_eq!(three, all[..3]);
    assert_eq!(bits(&cut.pose), bits(&full.pose));
    let none = loc.localize(&cq.c(), &mut []).unwrap();
    assert_eq!((none.num_candidates, none.total_candidates), (0, full.total_candidates));
}

#[test]
fn map_info_describes_the_map() {
    let map = map();
    let rust = Map::open(&tiny().map_path).unwrap();
    let mut info = semloc_map_info::default();
    // SAFETY: a live handle and a writable struct.
    check(unsafe { c::semloc_map_get_info(map.ptr(), &mut info) }).unwrap();
    assert_eq!(info.descriptor_kind, SEMLOC_DESCRIPTOR_U8);
    assert_eq!(info.descriptor_dim, rust.meta().descriptor_dim.get());
    assert_eq!(info.descriptor_bytes, info.descriptor_dim);
    assert_eq!(info.num_images as usize, rust.images().len());
    assert_eq!(info.num_points as usize, rust.points().len());
    assert_eq!(info.global_dim, rust.meta().global_source_dim.get());
    assert!(info.global_dim > 0 && info.has_labels);
    // SAFETY: NULL is checked.
    assert_eq!(unsafe { c::semloc_map_get_info(std::ptr::null(), &mut info) }, SEMLOC_NULL_PARAMETER);
    assert_eq!(last_error(), "semloc_map_get_info: `map` is NULL");
    // SAFETY: NULL is checked.
    assert_eq!(unsafe { c::semloc_map_get_info(map.ptr(), std::ptr::null_mut()) }, SEMLOC_NULL_PARAMETER);
    assert_eq!(last_error(), "semloc_map_get_info: `out_info` is NULL");
    // Freeing NULL does nothing.
    // SAFETY: NULL.
    unsafe { c::semloc_map_free(std::ptr::null_mut()) };
    // SAFETY: NULL.
    unsafe { c::semloc_localizer_free(std::ptr::null_mut()) };
    // A success clears the last error.
    // SAFETY: as above.
    check(unsafe { c::semloc_map_get_info(map.ptr(), &mut info) }).unwrap();
    assert_eq!(last_error(), "");
}

#[test]
fn opening_bad_maps_gives_their_status_and_the_runtimes_message() {
    let dir = tempfile::tempdir().unwrap();
    let open = |path: &std::path::Path, flags| failed(MapHandle::open(path, flags));
    let missing = dir.path().join("missing.semloc");
    let (status, message) = open(&missing, 0);
    assert_eq!(status, SEMLOC_IO);
    assert_eq!(message, Map::open(&missing).unwrap_err().to_string());

    let garbage = dir.path().join("garbage.semloc");
    std::fs::write(&garbage, b"not a map at all, just some bytes of text padding it out..........").unwrap();
    let (status, message) = open(&garbage, 0);
    assert_eq!(status, SEMLOC_MAP_FORMAT);
    assert_eq!(message, Map::open(&garbage).unwrap_err().to_string());

    // A map of a newer major format version (the header's u16 at byte 8).
    let (mut bytes, _) = ExampleMap::new(3).to_bytes().unwrap();
    bytes[8..10].copy_from_slice(&2u16.to_le_bytes());
    let newer = dir.path().join("newer.semloc");
    std::fs::write(&newer, &bytes).unwrap();
    let (status, message) = open(&newer, 0);
    assert_eq!(status, SEMLOC_MAP_VERSION);
    assert_eq!(message, Map::open(&newer).unwrap_err().to_string());
    assert!(message.contains("major version 2"), "{message}");

    // One flipped byte in the last section: opens (O(1) checks), fails verification.
    let (mut bytes, _) = ExampleMap::new(3).to_bytes().unwrap();
    let n = bytes.len();
    bytes[n - 10] ^= 0x40;
    let damaged = dir.path().join("damaged.semloc");
    std::fs::write(&damaged, &bytes).unwrap();
    assert!(MapHandle::open(&damaged, 0).is_ok());
    let (status, message) = open(&damaged, SEMLOC_MAP_VERIFY);
    assert_eq!(status, SEMLOC_MAP_FORMAT);
    assert_eq!(message, Map::open_verified(&damaged).unwrap_err().to_string());

    let (status, message) = open(&tiny().map_path, 6);
    assert_eq!(status, SEMLOC_INVALID_ARGUMENT);
    assert_eq!(message, "semloc_map_open: unknown map flags 0x6 (known: SEMLOC_MAP_VERIFY)");
    assert!(MapHandle::open(&tiny().map_path, SEMLOC_MAP_VERIFY).is_ok());

    let mut out = std::ptr::null_mut();
    // SAFETY: NULL is checked.
    assert_eq!(unsafe { c::semloc_map_open(std::ptr::null(), 0, &mut out) }, SEMLOC_NULL_PARAMETER);
    assert_eq!(last_error(), "semloc_map_open: `path` is NULL");
    let path = CString::new(tiny().map_path.as_os_str().as_encoded_bytes()).unwrap();
    // SAFETY: NULL is checked.
    assert_eq!(unsafe { c::semloc_map_open(path.as_ptr(), 0, std::ptr::null_mut()) }, SEMLOC_NULL_PARAMETER);
    assert_eq!(last_error(), "semloc_map_open: `out_map` is NULL");
}

#[test]
fn bad_configurations_are_refused() {
    let map = map();
    let with = |change: fn(&mut semloc_config)| {
        let mut config = default_config();
        change(&mut config);
        failed(LocalizerHandle::new(&map, &config))
    };
    assert_eq!(
        with(|c| c.mode = 9),
        (
            SEMLOC_INVALID_ARGUMENT,
            "semloc_localizer_new: unknown mode 9 (SEMLOC_MODE_SEMANTIC, _PLAIN or _RETRIEVAL)".into()
        )
    );
    let (status, message) = with(|c| c.ransac_threshold_px = f64::NAN);
    assert_eq!(status, SEMLOC_INVALID_ARGUMENT);
    assert!(message.contains("ransac_threshold_px"), "{message}");
    let (status, message) = with(|c| c.prior_min_confidence = 1.5);
    assert_eq!(status, SEMLOC_INVALID_ARGUMENT);
    assert!(message.contains("prior_min_confidence must be in [0, 1]"), "{message}");
    let (status, message) = with(|c| c.prior_fallback = 2);
    assert_eq!(
        (status, message.as_str()),
        (SEMLOC_INVALID_ARGUMENT, "semloc_localizer_new: `config->prior_fallback` must be 0 or 1")
    );
    let (status, message) = with(|c| c.second_mode_retry = 7);
    assert_eq!(
        (status, message.as_str()),
        (
            SEMLOC_INVALID_ARGUMENT,
            "semloc_localizer_new: invalid configuration: second_mode_retry must be one of SEMLOC_SECOND_LOOK_* (0, 1 or 2)"
        )
    );
    // Values the runtime checks come back as the runtime prints them.
    assert_eq!(
        with(|c| c.threads = 0),
        (SEMLOC_SETUP, "invalid localizer configuration: threads must be at least 1".into())
    );
    assert_eq!(
        with(|c| c.ratio = 1.5),
        (SEMLOC_SETUP, "invalid localizer configuration: ratio must be in (0, 1]".into())
    );

    let config = default_config();
    let mut out = std::ptr::null_mut();
    // SAFETY: NULL is checked.
    assert_eq!(unsafe { c::semloc_localizer_new(std::ptr::null(), &config, &mut out) }, SEMLOC_NULL_PARAMETER);
    assert_eq!(last_error(), "semloc_localizer_new: `map` is NULL");
    // SAFETY: NULL is checked.
    assert_eq!(unsafe { c::semloc_localizer_new(map.ptr(), std::ptr::null(), &mut out) }, SEMLOC_NULL_PARAMETER);
    // SAFETY: NULL is checked.
    assert_eq!(unsafe { c::semloc_localizer_new(map.ptr(), &config, std::ptr::null_mut()) }, SEMLOC_NULL_PARAMETER);
    assert!(out.is_null());
    // A misaligned config: one byte into an aligned buffer holding one.
    let mut bytes = vec![0u64; size_of::<semloc_config>() / 8 + 2];
    let misaligned = bytes.as_mut_ptr().cast::<u8>().wrapping_add(1).cast::<semloc_config>();
    // SAFETY: the pointer lies inside `bytes`; the alignment is checked before any read.
    assert_eq!(unsafe { c::semloc_localizer_new(map.ptr(), misaligned, &mut out) }, SEMLOC_MISALIGNED_POINTER);
    assert_eq!(
        last_error(),
        format!("semloc_localizer_new: `config` is not aligned to {} bytes", align_of::<semloc_config>())
    );
    // SAFETY: NULL is checked.
    assert_eq!(unsafe { c::semloc_config_default(std::ptr::null_mut()) }, SEMLOC_NULL_PARAMETER);
}

/// Calls `semloc_localize` with the query `change` made of a good one; returns the status
/// and message, and checks that the result was cleared and the localizer still works.
fn bad_query(loc: &mut LocalizerHandle, good: &CQuery, change: impl FnOnce(&mut semloc_query)) -> Failed {
    let mut q = good.c();
    change(&mut q);
    let mut candidates = [semloc_candidate::default(); 8];
    let before = loc.localize(&good.c(), &mut candidates).unwrap();
    let mut out = before;
    // SAFETY: the changed query's pointers are NULL, misaligned (checked) or point into
    // live buffers for their stated lengths; the result's candidate buffer is writable.
    let status = unsafe { c::semloc_localize(loc.ptr(), &q, &mut out) };
    let message = last_error();
    assert_ne!(status, SEMLOC_OK, "{message}");
    assert_eq!((out.outcome, out.has_pose, out.num_candidates), (semloc_outcome::SEMLOC_NOT_LOCALIZED, false, 0));
    assert_eq!((out.candidates, out.candidates_capacity), (candidates.as_mut_ptr(), candidates.len()));
    let after = loc.localize(&good.c(), &mut candidates).unwrap();
    assert_eq!(bits(&after.pose), bits(&before.pose), "the localizer is unchanged");
    (status, message)
}

#[test]
fn bad_queries_get_their_status_and_message() {
    let tiny = tiny();
    let map = map();
    let mut loc = localizer(&map, 2);
    let good = CQuery::new(&tiny.queries[0], 3);
    let q0 = good.query.clone();
    let row_bytes = q0.descriptors.len() / q0.keypoints.len();
    let ints = [7u32; 16];
    let floats = [0.5f32; 16];
    let doubles = [1.0f64; 16];
    let odd = |p: *const u8| p.wrapping_add(1);

    let (s, m) = bad_query(&mut loc, &good, |q| q.keypoints = std::ptr::null());
    assert_eq!((s, m.as_str()), (SEMLOC_NULL_PARAMETER, "semloc_localize: `query->keypoints` is NULL"));
    let (s, m) = bad_query(&mut loc, &good, |q| q.keypoints = odd(q.keypoints.cast()).cast());
    assert_eq!(
        (s, m.as_str()),
        (SEMLOC_MISALIGNED_POINTER, "semloc_localize: `query->keypoints` is not aligned to 4 bytes")
    );
    let (s, m) = bad_query(&mut loc, &good, |q| {
        q.global = odd(floats.as_ptr().cast()).cast();
        q.global_len = 2;
    });
    assert_eq!(
        (s, m.as_str()),
        (SEMLOC_MISALIGNED_POINTER, "semloc_localize: `query->global` is not aligned to 4 bytes")
    );
    let (s, m) = bad_query(&mut loc, &good, |q| {
        q.candidates = odd(ints.as_ptr().cast()).cast();
        q.num_candidates = 2;
    });
    assert_eq!(
        (s, m.as_str()),
        (SEMLOC_MISALIGNED_POINTER, "semloc_localize: `query->candidates` is not aligned to 4 bytes")
    );
    let (s, _) = bad_query(&mut loc, &good, |q| q.camera_params = odd(doubles.as_ptr().cast()).cast());
    assert_eq!(s, SEMLOC_MISALIGNED_POINTER);
    let (s, m) = bad_query(&mut loc, &good, |q| {
        q.candidates = std::ptr::null();
        q.num_candidates = 1;
    });
    assert_eq!((s, m.as_str()), (SEMLOC_NULL_PARAMETER, "semloc_localize: `query->candidates` is NULL"));

    // Wrong lengths: what the runtime checks comes back exactly as it prints.
    let (s, m) = bad_query(&mut loc, &good, |q| q.descriptors_len -= 1);
    let expected = QueryError::DescriptorBytes {
        got: q0.descriptors.len() - 1,
        expected: q0.descriptors.len(),
        features: q0.keypoints.len(),
        row_bytes,
    };
    assert_eq!((s, m), (SEMLOC_QUERY, expected.to_string()));
    let (s, m) = bad_query(&mut loc, &good, |q| q.num_keypoints = 0);
    assert_eq!((s, m), (SEMLOC_QUERY, QueryError::NoFeatures.to_string()));
    let (s, m) = bad_query(&mut loc, &good, |q| q.global_len = 3);
    let global_dim = q0.global.as_ref().unwrap().len();
    assert_eq!((s, m), (SEMLOC_QUERY, QueryError::GlobalDimension { got: 3, expected: global_dim }.to_string()));
    let not_an_image = [999_999u32];
    let (s, m) = bad_query(&mut loc, &good, |q| {
        q.candidates = not_an_image.as_ptr();
        q.num_candidates = 1;
    });
    assert_eq!((s, m), (SEMLOC_QUERY, QueryError::InvalidCandidate(999_999).to_string()));
    let mut outside = q0.keypoints.clone();
    outside[1] = [-1.0, 3.0];
    let (s, m) = bad_query(&mut loc, &good, |q| q.keypoints = outside.as_ptr().cast());
    let (w, h) = (q0.camera.width, q0.camera.height);
    assert_eq!((s, m), (SEMLOC_QUERY, QueryError::InvalidKeypoint { index: 1, width: w, height: h }.to_string()));
    let (s, m) = bad_query(&mut loc, &good, |q| {
        q.labels = std::ptr::null();
        q.labels_len = 0;
    });
    assert_eq!((s, m), (SEMLOC_QUERY, QueryError::NoSemantics.to_string()));

    // The camera.
    let (s, m) = bad_query(&mut loc, &good, |q| q.num_camera_params -= 1);
    let model = q0.camera.model;
    let count =
        CameraError::ParamCount { model: model.name(), expected: model.num_params(), got: model.num_params() - 1 };
    assert_eq!((s, m), (SEMLOC_INVALID_ARGUMENT, count.to_string()));
    let (s, m) = bad_query(&mut loc, &good, |q| q.camera_model = 42);
    assert_eq!(
        (s, m.as_str()),
        (SEMLOC_INVALID_ARGUMENT, "semloc_localize: unknown camera model id 42 (COLMAP ids 0 to 11)")
    );
    let (s, m) = bad_query(&mut loc, &good, |q| q.camera_model = 7);
    assert_eq!((s, m), (SEMLOC_INVALID_ARGUMENT, CameraError::UnsupportedModel("FOV").to_string()));

    // The label image: a stride shorter than the width, a short buffer, no size.
    let labels = q0.labels.as_ref().unwrap();
    let (s, m) = bad_query(&mut loc, &good, |q| q.label_stride = labels.width - 1);
    let stride =
        format!("semloc_localize: label image stride {} is shorter than its width {}", labels.width - 1, labels.width);
    assert_eq!((s, m), (SEMLOC_INVALID_ARGUMENT, stride));
    let (s, m) = bad_query(&mut loc, &good, |q| q.labels_len -= 4);
    let needed = (labels.width as usize + 3) * (labels.height as usize - 1) + labels.width as usize;
    let len = (labels.width as usize + 3) * labels.height as usize - 4;
    assert_eq!(
        (s, m),
        (SEMLOC_INSUFFICIENT_SIZE, format!("semloc_localize: `query->labels` holds {len} bytes, {needed} are needed"))
    );
    let (s, m) = bad_query(&mut loc, &good, |q| q.label_height = 0);
    assert_eq!((s, m.as_str()), (SEMLOC_INVALID_ARGUMENT, "semloc_localize: label image of zero width or height"));

    // The prior.
    let centre = [0.0, 0.0, 0.0];
    let mut bad_prior = good_prior_of(&good, centre);
    bad_prior.prior.as_mut().unwrap().covariance[4] = -1.0;
    let (s, m) = bad_query(&mut loc, &good, |q| q.prior = bad_prior.c().prior);
    assert_eq!((s, m), (SEMLOC_QUERY, QueryError::InvalidPrior.to_string()));
    let mut flag = good_prior_of(&good, centre);
    flag.prior.as_mut().unwrap().has_rotation = 2;
    let (s, m) = bad_query(&mut loc, &good, |q| q.prior = flag.c().prior);
    assert_eq!(
        (s, m.as_str()),
        (SEMLOC_INVALID_ARGUMENT, "semloc_localize: `query->prior->has_rotation` must be 0 or 1")
    );
    let (s, _) = bad_query(&mut loc, &good, |q| q.prior = odd(doubles.as_ptr().cast()).cast());
    assert_eq!(s, SEMLOC_MISALIGNED_POINTER);
}

fn good_prior_of(good: &CQuery, centre: [f64; 3]) -> CQuery {
    let mut with = CQuery::new(&good.query, 3);
    with.prior = Some(position_prior(centre, 10.0));
    with
}

#[test]
fn bad_handles_and_results_get_their_status() {
    let tiny = tiny();
    let map = map();
    let mut loc = localizer(&map, 1);
    let good = CQuery::new(&tiny.queries[0], 0);
    let q = good.c();
    let mut out = semloc_result::empty(std::ptr::null_mut(), 0);
    // SAFETY: NULL handles and pointers are checked.
    let status = unsafe { c::semloc_localize(std::ptr::null_mut(), &q, &mut out) };
    assert_eq!((status, last_error().as_str()), (SEMLOC_NULL_PARAMETER, "semloc_localize: `localizer` is NULL"));
    // SAFETY: as above.
    let status = unsafe { c::semloc_localize(loc.ptr(), std::ptr::null(), &mut out) };
    assert_eq!((status, last_error().as_str()), (SEMLOC_NULL_PARAMETER, "semloc_localize: `query` is NULL"));
    // SAFETY: as above.
    let status = unsafe { c::semloc_localize(loc.ptr(), &q, std::ptr::null_mut()) };
    assert_eq!((status, last_error().as_str()), (SEMLOC_NULL_PARAMETER, "semloc_localize: `out` is NULL"));
    let mut out = semloc_result::empty(std::ptr::null_mut(), 4);
    // SAFETY: as above.
    let status = unsafe { c::semloc_localize(loc.ptr(), &q, &mut out) };
    assert_eq!((status, last_error().as_str()), (SEMLOC_NULL_PARAMETER, "semloc_localize: `out->candidates` is NULL"));
    let mut raw = [0u64; 64];
    let misaligned = raw.as_mut_ptr().cast::<u8>().wrapping_add(4).cast::<semloc_candidate>();
    let mut out = semloc_result::empty(misaligned, 2);
    // SAFETY: the misaligned buffer lies inside `raw`; alignment is checked before writing.
    let status = unsafe { c::semloc_localize(loc.ptr(), &q, &mut out) };
    assert_eq!(status, SEMLOC_MISALIGNED_POINTER, "{}", last_error());
    assert_eq!(raw, [0u64; 64], "nothing written");
    // The result struct itself misaligned.
    let misaligned_out = raw.as_mut_ptr().cast::<u8>().wrapping_add(4).cast::<semloc_result>();
    // SAFETY: as above.
    let status = unsafe { c::semloc_localize(loc.ptr(), &q, misaligned_out) };
    assert_eq!(
        (status, last_error().as_str()),
        (SEMLOC_MISALIGNED_POINTER, "semloc_localize: `out` is not aligned to 8 bytes")
    );

    // The label buffer of the handle is too small for a padded label image; a packed one
    // is read in place whatever its size.
    let mut config = default_config();
    config.max_label_pixels = 16;
    let mut small = LocalizerHandle::new(&map, &config).unwrap();
    assert!(small.localize(&good.c(), &mut []).is_ok());
    let padded = CQuery::new(&tiny.queries[0], 1);
    let (status, message) = failed(small.localize(&padded.c(), &mut []));
    let l = tiny.queries[0].labels.as_ref().unwrap();
    let pixels = (l.width * l.height) as usize;
    assert_eq!(status, SEMLOC_INSUFFICIENT_SIZE);
    assert_eq!(
        message,
        format!(
            "semloc_localize: `label buffer (semloc_config::max_label_pixels)` holds 16 bytes, {pixels} are needed"
        )
    );
}

#[test]
fn the_last_error_is_truncated_at_a_character_boundary() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("carte-été.semloc");
    let (_, message) = failed(MapHandle::open(&path, 0));
    assert!(message.contains("été"), "{message}");
    // SAFETY: NULL with length 0 asks for the length.
    let full = unsafe { c::semloc_last_error(std::ptr::null_mut(), 0) };
    assert_eq!(full, message.len());
    let e = message.find("été").unwrap();
    // Room for "...\xc3" only: the partial character is left out.
    let mut buf = vec![0xFFu8; e + 2];
    // SAFETY: writable for its length.
    let full = unsafe { c::semloc_last_error(buf.as_mut_ptr().cast(), buf.len()) };
    assert_eq!(full, message.len());
    assert_eq!(&buf[..e], &message.as_bytes()[..e]);
    assert_eq!(buf[e], 0, "NUL right after the last whole character");
    let mut one = [0xFFu8; 1];
    // SAFETY: as above.
    unsafe { c::semloc_last_error(one.as_mut_ptr().cast(), 1) };
    assert_eq!(one, [0]);
}

#[test]
fn panics_become_a_status() {
    let map = map();
    let mut info = semloc_map_info::default();
    panic_next_call();
    // SAFETY: a live handle and a writable struct.
    let status = unsafe { c::semloc_map_get_info(map.ptr(), &mut info) };
    assert_eq!(status, SEMLOC_PANIC);
    let message = last_error();
    assert_eq!(
        message,
        "semloc_map_get_info: panic (a bug in semloc, please report it): forced by the test hook in semloc_map_get_info"
    );

    let tiny = tiny();
    let mut loc = localizer(&map, 2);
    let q = CQuery::new(&tiny.queries[0], 0);
    panic_next_call();
    assert_eq!(failed(loc.localize(&q.c(), &mut [])).0, SEMLOC_PANIC);
    // Functions without a status give their neutral value.
    panic_next_call();
    assert_eq!(c::semloc_abi_version(), 0);
    assert!(last_error().contains("semloc_abi_version: panic"));
    panic_next_call();
    // SAFETY: static string.
    assert_eq!(unsafe { CStr::from_ptr(c::semloc_version()) }.to_bytes(), b"");
    panic_next_call();
    // SAFETY: NULL with length 0.
    assert_eq!(unsafe { c::semloc_last_error(std::ptr::null_mut(), 0) }, 0);
    // The forced panic came before the body: the handles are intact.
    assert!(loc.localize(&q.c(), &mut []).is_ok());
}

#[test]
fn the_map_handle_may_be_freed_before_its_localizers() {
    let tiny = tiny();
    let q = CQuery::new(&tiny.queries[0], 0);
    let map = map();
    let mut loc = localizer(&map, 2);
    let before = loc.localize(&q.c(), &mut []).unwrap();
    drop(map);
    let after = loc.localize(&q.c(), &mut []).unwrap();
    assert_eq!(bits(&before.pose), bits(&after.pose));
    assert!(after.has_pose);
}

#[test]
fn localizers_over_one_map_on_several_threads_give_the_single_threaded_results() {
    let tiny = tiny();
    let queries: Vec<CQuery> = tiny.queries.iter().map(|q| CQuery::new(q, 2)).collect();
    let map = map();
    let run = |loc: &mut LocalizerHandle| -> Vec<(semloc_outcome, [u64; 7], u32)> {
        queries
            .iter()
            .map(|q| {
                let r = loc.localize(&q.c(), &mut []).unwrap();
                (r.outcome, bits(&r.pose), r.inliers)
            })
            .collect()
    };
    let expected = run(&mut localizer(&map, 1));
    assert!(expected.iter().any(|(o, _, _)| *o == semloc_outcome::SEMLOC_LOCALIZED));
    std::thread::scope(|s| {
        let workers: Vec<_> = [1, 2, 1, 2]
            .into_iter()
            .map(|threads| {
                let (map, run) = (&map, &run);
                s.spawn(move || {
                    // Each thread builds its own localizer over the shared handle.
                    let mut loc = localizer(map, threads);
                    (0..3).map(|_| run(&mut loc)).collect::<Vec<_>>()
                })
            })
            .collect();
        for w in workers {
            for round in w.join().unwrap() {
                assert_eq!(round, expected);
            }
        }
    });
    // Plain mode too, as a different configuration on the same map.
    let mut config = default_config();
    config.mode = SEMLOC_MODE_PLAIN;
    assert!(LocalizerHandle::new(&map, &config).is_ok());
}

#[test]
fn poses_are_formatted_as_map_tools_writes_them() {
    use glam::{DQuat, DVec3};
    use runtime::Pose;
    let format = |pose: &semloc_pose, len: usize| -> (semloc_status, String, usize) {
        let mut buf = vec![0xFFu8; len];
        let mut written = usize::MAX;
        // SAFETY: a pose, a buffer writable for its length, a writable length.
        let status = unsafe { c::semloc_format_pose(pose, buf.as_mut_ptr().cast(), len, &mut written) };
        let end = buf.iter().position(|b| *b == 0).unwrap_or(len);
        (status, String::from_utf8(buf[..end].to_vec()).unwrap(), written)
    };
    let poses = [
        Pose::new(DQuat::from_euler(glam::EulerRot::XYZ, 0.1, -2.9, 0.3), DVec3::new(0.1, -7.0, 1e-17)),
        Pose::new(-DQuat::from_rotation_z(0.5), DVec3::new(1.0 / 3.0, 2e10, -0.0)),
        Pose::new(DQuat::IDENTITY, DVec3::new(f64::MAX, -f64::MIN_POSITIVE, 5e-324)),
        Pose::IDENTITY,
    ];
    for pose in &poses {
        let mut expected = Vec::new();
        map_tools::export::text::write_poses_to(&mut expected, &[("a".to_owned(), *pose)]).unwrap();
        let expected = String::from_utf8(expected).unwrap();
        let (status, text, len) = format(&pose.into(), SEMLOC_POSE_TEXT_MAX);
        assert_eq!(status, SEMLOC_OK);
        assert_eq!(format!("a {text}\n"), expected);
        assert_eq!(len, text.len());
    }
    // The canonical sign of a pose given with qw < 0.
    let negative = semloc_pose { quat_wxyz: [-0.5, 0.5, -0.5, 0.5], translation: [1.0, 2.0, 3.0] };
    assert_eq!(format(&negative, 64).1, "0.5 -0.5 0.5 -0.5 1 2 3");
    // Too short: nothing but the NUL, and the length needed.
    let (status, text, len) = format(&negative, 10);
    assert_eq!((status, text.as_str(), len), (SEMLOC_INSUFFICIENT_SIZE, "", 23));
    assert_eq!(last_error(), "semloc_format_pose: `buf` holds 10 bytes, 24 are needed");
    let (status, text, _) = format(&negative, 24);
    assert_eq!((status, text.len()), (SEMLOC_OK, 23));
    // SAFETY: NULL is checked.
    let status = unsafe { c::semloc_format_pose(std::ptr::null(), std::ptr::null_mut(), 0, std::ptr::null_mut()) };
    assert_eq!(status, SEMLOC_NULL_PARAMETER);
    // NULL with length 0 asks for the length.
    let mut needed = 0;
    // SAFETY: a pose, NULL with length 0, a writable length.
    let status = unsafe { c::semloc_format_pose(&negative, std::ptr::null_mut(), 0, &mut needed) };
    assert_eq!((status, needed), (SEMLOC_INSUFFICIENT_SIZE, 23));
    // SAFETY: NULL with a length is checked.
    let status = unsafe { c::semloc_format_pose(&negative, std::ptr::null_mut(), 8, &mut needed) };
    assert_eq!(status, SEMLOC_NULL_PARAMETER);
}
