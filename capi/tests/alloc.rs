//! `semloc_localize` and `semloc_track` allocate nothing, at 1 and 2 threads: with label images read in
//! place and copied from a padded stride, with priors, with the candidates written out,
//! and on the error path (a refused query sets the thread's last error without
//! allocating, and reading it back allocates nothing either). A counting global allocator
//! (stats_alloc, which counts on every thread) watches whole batches.
//! One test in its own binary, so no other test allocates meanwhile.

mod common;

use common::capi as c;
use common::capi::error::semloc_status;
use common::capi::result::semloc_candidate;
use common::{CQuery, LocalizerHandle, MapHandle, TrackerHandle, default_config, position_prior, tiny, tiny_odometry};
use stats_alloc::{INSTRUMENTED_SYSTEM, Region, StatsAlloc};
use std::alloc::System;

#[global_allocator]
static GLOBAL: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

#[test]
fn localize_through_the_c_abi_does_not_allocate() {
    let tiny = tiny();
    // The counter counts (so zero below means something).
    let probe = Region::new(GLOBAL);
    std::hint::black_box(vec![0u8; 64]);
    assert!(probe.change().allocations > 0);

    let gt: std::collections::HashMap<String, runtime::Pose> =
        map_tools::import::text::read_poses(tiny.data.join("gt_poses.txt")).unwrap().into_iter().collect();
    // Every query three ways: packed labels, labels with a padded stride, and padded with
    // a prior 10 m off the truth.
    let mut queries = Vec::new();
    for q in &tiny.queries {
        queries.push(CQuery::new(q, 0));
        queries.push(CQuery::new(q, 7));
        let mut with_prior = CQuery::new(q, 7);
        let centre = gt[&q.name].center() + glam::DVec3::new(10.0, 0.0, 0.0);
        with_prior.prior = Some(position_prior(centre.to_array(), 8.0));
        queries.push(with_prior);
    }
    let c_queries: Vec<_> = queries.iter().map(CQuery::c).collect();
    let mut refused = c_queries[0];
    refused.num_keypoints = 0;
    refused.descriptors_len = 0;

    let map = MapHandle::open(&tiny.map_path, 0).unwrap();
    // Every localizer lives to the end of the test: a freed localizer's worker threads
    // exit asynchronously (freeing and allocating in thread teardown), which would land in
    // a later localizer's measured region.
    let mut localizers = Vec::new();
    for threads in [1, 2] {
        let mut config = default_config();
        config.threads = threads;
        localizers.push((threads, LocalizerHandle::new(&map, &config).unwrap()));
    }
    let mut trackers = Vec::new();
    for threads in [1, 2] {
        let mut config = default_config();
        config.threads = threads;
        trackers.push((threads, TrackerHandle::new(&map, &config, None).unwrap()));
    }
    let mut candidates = vec![semloc_candidate::default(); 16];
    let mut message = [0u8; 256];
    for (threads, localizer) in &mut localizers {
        let mut run = |localizer: &mut LocalizerHandle| {
            let mut localized = 0;
            for q in &c_queries {
                localized += localizer.localize(q, &mut candidates).unwrap().has_pose as usize;
            }
            let mut out = c::result::semloc_result::empty(candidates.as_mut_ptr(), candidates.len());
            // SAFETY: a live handle, a query of live buffers, a writable result.
            let status = unsafe { c::semloc_localize(localizer.ptr(), &refused, &mut out) };
            assert_eq!(status, semloc_status::SEMLOC_QUERY);
            // SAFETY: writable for its length.
            let len = unsafe { c::semloc_last_error(message.as_mut_ptr().cast(), message.len()) };
            assert_eq!(&message[..len], b"the query has no features");
            localized
        };
        // Warm-up: thread-locals (the last error, the pool's latches) are set up on first use.
        run(localizer);
        let region = Region::new(GLOBAL);
        let mut localized = 0;
        for _ in 0..4 {
            localized += run(localizer);
        }
        let stats = region.change();
        assert_eq!(stats.allocations, 0, "{threads} threads: {stats:?}");
        assert_eq!(stats.reallocations, 0, "{threads} threads: {stats:?}");
        assert!(localized > 0, "{threads} threads localized nothing");
    }

    // A drive: the queries in order with their odometry steps (packed labels; every fourth
    // with its prior, as a GNSS fix), then a refused frame and a reset.
    let odometry = tiny_odometry();
    let drive: Vec<_> = (0..tiny.queries.len())
        .map(|i| (if i % 4 == 0 { c_queries[3 * i + 2] } else { c_queries[3 * i] }, odometry[i]))
        .collect();
    for (threads, tracker) in &mut trackers {
        let mut run = |tracker: &mut TrackerHandle| {
            let mut localized = 0;
            for (q, step) in &drive {
                localized += tracker.track(q, step.as_ref(), &mut candidates).unwrap().0.has_pose as usize;
            }
            let mut out = c::result::semloc_result::empty(candidates.as_mut_ptr(), candidates.len());
            // SAFETY: a live handle, a query of live buffers, NULL odometry and info, a
            // writable result.
            let status =
                unsafe { c::semloc_track(tracker.ptr(), &refused, std::ptr::null(), &mut out, std::ptr::null_mut()) };
            assert_eq!(status, semloc_status::SEMLOC_QUERY);
            tracker.reset();
            localized
        };
        run(tracker);
        let region = Region::new(GLOBAL);
        let mut localized = 0;
        for _ in 0..4 {
            localized += run(tracker);
        }
        let stats = region.change();
        assert_eq!(stats.allocations, 0, "tracker, {threads} threads: {stats:?}");
        assert_eq!(stats.reallocations, 0, "tracker, {threads} threads: {stats:?}");
        assert!(localized > 0, "tracker, {threads} threads localized nothing");
    }
}
