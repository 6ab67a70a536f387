//! The tracker through the C ABI: a drive tracked by `semloc_track` gives the runtime
//! tracker's results bit for bit (odometry predictions, GNSS fixes, dead reckoning), a
//! refused frame leaves it as it was, `semloc_tracker_reset` forgets the drive, and bad
//! handles, options and odometry get their status and message.

mod common;

use common::capi as c;
use common::capi::error::semloc_status::*;
use common::capi::result::{semloc_candidate, semloc_outcome, semloc_pose, semloc_result};
use common::capi::tracker::{semloc_prior_source, semloc_track_info, semloc_tracker_options};
use common::{CQuery, MapHandle, TrackerHandle, default_config, last_error, position_prior, tiny, tiny_odometry};
use runtime::Pose;
use runtime::map::Map;
use runtime::pipeline::{Localizer, Query, Status};
use runtime::tracker::{Frame, PriorSource, Tracker, TrackerOptions};

/// A change that makes tracker options invalid, and the message it gets.
type BadOption = (fn(&mut semloc_tracker_options), &'static str);

fn bits(pose: &semloc_pose) -> [u64; 7] {
    let [qw, qx, qy, qz] = pose.quat_wxyz;
    let [tx, ty, tz] = pose.translation;
    [qw, qx, qy, qz, tx, ty, tz].map(f64::to_bits)
}

/// The tiny world's queries as a C caller holds them: every fourth with a GNSS fix 3 m
/// off the truth (σ 5 m), so that frames without a prediction use it.
fn drive() -> Vec<CQuery> {
    let tiny = tiny();
    let gt: std::collections::HashMap<String, Pose> =
        map_tools::import::text::read_poses(tiny.data.join("gt_poses.txt")).unwrap().into_iter().collect();
    let mut queries = Vec::new();
    for (i, q) in tiny.queries.iter().enumerate() {
        let mut cq = CQuery::new(q, 0);
        if i % 4 == 0 {
            let centre = gt[&q.name].center() + glam::DVec3::new(3.0, 0.0, 0.0);
            cq.prior = Some(position_prior(centre.to_array(), 5.0));
        }
        queries.push(cq);
    }
    queries
}

#[test]
fn a_drive_tracked_through_the_abi_equals_the_runtimes_tracker() {
    let tiny = tiny();
    let queries = drive();
    let odometry = tiny_odometry();
    assert!(odometry.iter().filter(|o| o.is_some()).count() >= 10, "the tiny world has drives");
    let config = default_config();
    let (runtime_config, label_pixels) = config.runtime_config().unwrap();
    let rust_map = std::sync::Arc::new(Map::open(&tiny.map_path).unwrap());
    let mut rust = Tracker::new(Localizer::new(rust_map, runtime_config).unwrap(), TrackerOptions::default());
    let map = MapHandle::open(&tiny.map_path, 0).unwrap();
    // NULL options and the defaults' struct are the same tracker.
    let defaults = c::semloc_tracker_options_default();
    let mut trackers =
        [TrackerHandle::new(&map, &config, None).unwrap(), TrackerHandle::new(&map, &config, Some(&defaults)).unwrap()];
    let mut candidates = vec![semloc_candidate::default(); 64];
    let mut labels = vec![0u8; label_pixels];
    let mut sources = [0usize; 3];
    let (mut predicted, mut localized, mut refused) = (0, 0, 0);
    for (i, (cq, step)) in queries.iter().zip(&odometry).enumerate() {
        let name = &cq.query.name;
        // The runtime's tracker, fed what the C caller gives: the query's prior is the GNSS
        // fix, the odometry the pose the ABI reads.
        let c_query = cq.c();
        let query = c::query::to_runtime(&c_query, &mut labels).unwrap();
        let motion = step.map(|s| Pose::from_wxyz_t(s.quat_wxyz, s.translation).unwrap());
        let frame = Frame { query: Query { prior: None, ..query }, odometry: motion, gnss: query.prior };
        let expected = rust.track(&frame).unwrap();
        for tracker in &mut trackers {
            // Every third frame, first a frame the runtime refuses (its descriptors cut
            // short) and without odometry: the tracker must keep what it carries.
            if i % 3 == 1 {
                let mut bad = c_query;
                bad.descriptors_len -= 1;
                let status = tracker.track(&bad, None, &mut candidates).unwrap_err();
                assert_eq!(status.0, SEMLOC_QUERY, "{name}: {}", status.1);
                refused += 1;
            }
            let (got, info) = tracker.track(&c_query, step.as_ref(), &mut candidates).unwrap();
            let loc = &expected.localization;
            let outcome = match loc.status {
                Status::Localized => semloc_outcome::SEMLOC_LOCALIZED,
                Status::Rejected(_) => semloc_outcome::SEMLOC_REJECTED,
                Status::NotLocalized => semloc_outcome::SEMLOC_NOT_LOCALIZED,
            };
            assert_eq!(got.outcome, outcome, "{name}");
            assert_eq!(got.has_pose, loc.pose.is_some(), "{name}");
            if let Some(p) = loc.pose {
                assert_eq!(bits(&got.pose), bits(&(&p).into()), "{name}");
            }
            assert_eq!(got.confidence.to_bits(), loc.confidence.to_bits(), "{name}");
            assert_eq!(got.prior.had_prior, loc.prior.is_some(), "{name}");
            let source = match expected.prior_source {
                PriorSource::None => semloc_prior_source::SEMLOC_PRIOR_NONE,
                PriorSource::Odometry => semloc_prior_source::SEMLOC_PRIOR_ODOMETRY,
                PriorSource::Gnss => semloc_prior_source::SEMLOC_PRIOR_GNSS,
            };
            assert_eq!(info.prior_source, source, "{name}");
            assert_eq!(info.has_predicted, expected.predicted.is_some(), "{name}");
            if let Some(p) = expected.predicted {
                assert_eq!(bits(&info.predicted), bits(&(&p).into()), "{name}");
            }
            assert_eq!(info.failures, expected.failures, "{name}");
        }
        sources[expected.prior_source as usize] += 1;
        predicted += usize::from(expected.predicted.is_some());
        localized += usize::from(expected.localization.pose.is_some());
    }
    // The drive went through every path: global retrieval, GNSS fixes and odometry.
    assert!(sources.iter().all(|&n| n > 0), "prior sources (none, odometry, gnss): {sources:?}");
    assert!(predicted > 0 && localized > 0 && refused > 0, "{predicted} predicted, {localized} localized");
}

#[test]
fn reset_forgets_the_drive() {
    let queries = drive();
    let odometry = tiny_odometry();
    let map = MapHandle::open(&tiny().map_path, 0).unwrap();
    let mut tracker = TrackerHandle::new(&map, &default_config(), None).unwrap();
    let mut candidates = [semloc_candidate::default(); 4];
    // The first frame with odometry after a localized one gets a prediction; after a reset,
    // the same frame gets none.
    let mut checked = false;
    for (i, (cq, step)) in queries.iter().zip(&odometry).enumerate().skip(1) {
        let (Some(step), None) = (step, &cq.prior) else { continue };
        let mut fresh = TrackerHandle::new(&map, &default_config(), None).unwrap();
        let (previous, _) = fresh.track(&queries[i - 1].c(), odometry[i - 1].as_ref(), &mut candidates).unwrap();
        if !previous.has_pose {
            continue;
        }
        let (_, info) = fresh.track(&cq.c(), Some(step), &mut candidates).unwrap();
        assert!(info.has_predicted);
        assert_eq!(info.prior_source, semloc_prior_source::SEMLOC_PRIOR_ODOMETRY);

        tracker.track(&queries[i - 1].c(), odometry[i - 1].as_ref(), &mut candidates).unwrap();
        tracker.reset();
        let (_, info) = tracker.track(&cq.c(), Some(step), &mut candidates).unwrap();
        assert_eq!(info, semloc_track_info { failures: info.failures, ..semloc_track_info::default() });
        checked = true;
        break;
    }
    assert!(checked, "no localized frame followed by an odometry step");
}

#[test]
fn bad_trackers_options_and_odometry_get_their_status() {
    let map = MapHandle::open(&tiny().map_path, 0).unwrap();
    let config = default_config();
    let defaults = c::semloc_tracker_options_default();
    assert_eq!(defaults, TrackerOptions::default().into());
    let bad_options: [BadOption; 5] = [
        (|o| o.drift_per_distance = -0.1, "drift_per_distance must be non-negative and finite"),
        (|o| o.heading_drift_per_distance = f64::NAN, "heading_drift_per_distance must be non-negative and finite"),
        (|o| o.min_sigma = f64::INFINITY, "min_sigma must be non-negative and finite"),
        (|o| o.min_rotation_sigma = -1.0, "min_rotation_sigma must be non-negative and finite"),
        (|o| o.max_sigma = 0.0, "max_sigma must be positive and finite"),
    ];
    for (change, message) in bad_options {
        let mut options = defaults;
        change(&mut options);
        let Err((status, text)) = TrackerHandle::new(&map, &config, Some(&options)) else {
            panic!("{message}: accepted");
        };
        assert_eq!(
            (status, text.as_str()),
            (SEMLOC_INVALID_ARGUMENT, format!("semloc_tracker_new: invalid configuration: {message}").as_str())
        );
    }
    let mut bad_config = config;
    bad_config.min_confidence = 2.0;
    let (status, _) = TrackerHandle::new(&map, &bad_config, None).err().unwrap();
    assert_eq!(status, SEMLOC_INVALID_ARGUMENT);
    let mut out_tracker = std::ptr::null_mut();
    // SAFETY: NULL pointers are checked.
    let status = unsafe { c::semloc_tracker_new(std::ptr::null(), &config, std::ptr::null(), &mut out_tracker) };
    assert_eq!((status, last_error().as_str()), (SEMLOC_NULL_PARAMETER, "semloc_tracker_new: `map` is NULL"));
    assert!(out_tracker.is_null());

    let queries = drive();
    let mut tracker = TrackerHandle::new(&map, &config, None).unwrap();
    let mut candidates = [semloc_candidate::default(); 4];
    let q = queries[0].c();
    for quat_wxyz in [[0.0; 4], [f64::NAN, 0.0, 0.0, 1.0]] {
        let step = semloc_pose { quat_wxyz, translation: [0.0, 0.0, -5.0] };
        let (status, text) = tracker.track(&q, Some(&step), &mut candidates).unwrap_err();
        assert_eq!(status, SEMLOC_INVALID_ARGUMENT);
        assert_eq!(
            text,
            "semloc_track: `odometry` is no pose: its quaternion must be non-zero and finite, its translation finite"
        );
    }
    let step = semloc_pose { quat_wxyz: [1.0, 0.0, 0.0, 0.0], translation: [0.0, f64::INFINITY, 0.0] };
    assert_eq!(tracker.track(&q, Some(&step), &mut candidates).unwrap_err().0, SEMLOC_INVALID_ARGUMENT);

    let mut out = semloc_result::empty(candidates.as_mut_ptr(), candidates.len());
    let mut info = semloc_track_info { failures: 7, ..semloc_track_info::default() };
    // SAFETY: NULL handles are checked; the other pointers are live.
    let status = unsafe { c::semloc_track(std::ptr::null_mut(), &q, std::ptr::null(), &mut out, &mut info) };
    assert_eq!((status, last_error().as_str()), (SEMLOC_NULL_PARAMETER, "semloc_track: `tracker` is NULL"));
    assert_eq!(info, semloc_track_info::default(), "info is cleared on failure");
    // SAFETY: as above.
    let status = unsafe { c::semloc_track(tracker.ptr(), std::ptr::null(), std::ptr::null(), &mut out, &mut info) };
    assert_eq!((status, last_error().as_str()), (SEMLOC_NULL_PARAMETER, "semloc_track: `query` is NULL"));
    // A NULL info is allowed.
    // SAFETY: a live handle, a live query, a writable result.
    let status = unsafe { c::semloc_track(tracker.ptr(), &q, std::ptr::null(), &mut out, std::ptr::null_mut()) };
    assert_eq!(status, SEMLOC_OK);
    // SAFETY: NULL is checked.
    assert_eq!(unsafe { c::semloc_tracker_reset(std::ptr::null_mut()) }, SEMLOC_NULL_PARAMETER);
    // SAFETY: freeing NULL does nothing.
    unsafe { c::semloc_tracker_free(std::ptr::null_mut()) };
}
