//! `Localizer::localize` allocates nothing, with 1 and with 2 worker threads, with and
//! without priors (gated and falling back), on a compressed map too, and neither does the
//! tracker per frame: a counting global allocator (stats_alloc, which counts on every
//! thread) watches whole batches. A binary of its own without the libtest harness (see
//! `support/alloc_harness.rs`), so nothing else allocates meanwhile.

mod common;
#[path = "support/alloc_harness.rs"]
mod harness;

use glam::DVec3;
use map_tools::localize::LoadedQuery;
use semloc::geometry::Pose;
use semloc::pipeline::{Localizer, LocalizerConfig, Mode, Prior, Query, SecondModeRetry};
use semloc::tracker::{Frame, Tracker, TrackerOptions};
use stats_alloc::{INSTRUMENTED_SYSTEM, Region, StatsAlloc};
use std::alloc::System;

#[global_allocator]
static GLOBAL: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

fn main() {
    harness::run(&[("localize_does_not_allocate", localize_does_not_allocate)]);
}

fn localize_does_not_allocate() {
    let tiny = common::tiny();
    let map = tiny.map();
    // The counter counts (so zero below means something).
    let probe = Region::new(GLOBAL);
    std::hint::black_box(vec![0u8; 64]);
    assert!(probe.change().allocations > 0);

    // Every localizer lives to the end of the test: a dropped localizer's pool threads
    // exit asynchronously (freeing and allocating in thread teardown), which would land in
    // a later localizer's measured region.
    let mut localizers = Vec::new();
    for threads in [1, 2] {
        for mode in [Mode::Semantic, Mode::Plain, Mode::Retrieval] {
            let mut config = LocalizerConfig::default();
            config.threads = threads;
            config.mode = mode;
            // With two threads, split the retrieval scan over both workers even on tiny.
            config.parallel_retrieval_min_images = 0;
            // The second look at a rejected pose allocates nothing either, in plain mode too
            // (where it takes night poses on tiny back to the right copy).
            config.second_mode_retry = if threads == 2 { SecondModeRetry::Always } else { SecondModeRetry::Never };
            localizers.push(("tiny", threads, mode, Localizer::new(&map, config).unwrap()));
        }
    }
    // A compressed map: each query's descriptors are projected into its code, split over the
    // two workers, and matched as I4 codes.
    let compressed = tiny.compressed_map();
    let mut config = LocalizerConfig::default();
    config.threads = 2;
    localizers.push(("tiny pca64-int4", 2, Mode::Semantic, Localizer::new(&compressed, config).unwrap()));
    // A prior per query, 10 m off the truth (gated retrieval, the final check), and one
    // 300 m off (the gated run fails and falls back to global retrieval).
    let gt: std::collections::HashMap<String, Pose> =
        map_tools::import::text::read_poses(tiny.data.join("gt_poses.txt")).unwrap().into_iter().collect();
    let up = DVec3::new(map.meta().up[0].get().into(), map.meta().up[1].get().into(), map.meta().up[2].get().into());
    let prior_of = |name: &str, offset: f64| {
        let centre = gt[name].center() + up.any_orthonormal_vector() * offset;
        Some(Prior::position(centre, 8.0, 8.0, up))
    };
    for (name, threads, mode, localizer) in &mut localizers {
        let (name, threads, mode) = (*name, *threads, *mode);
        let priors: Vec<_> =
            tiny.queries.iter().flat_map(|q| [prior_of(&q.name, 10.0), prior_of(&q.name, 300.0)]).collect();
        // Poses localized, and those of them from the second look.
        let run = |localizer: &mut Localizer<_, _>, q: &LoadedQuery, prior| {
            let with = localizer.localize(&Query { prior, ..common::query(q) }).unwrap();
            let without = localizer.localize(&common::query(q)).unwrap();
            let count = |f: fn(&semloc::pipeline::Localization) -> bool| f(&with) as usize + f(&without) as usize;
            (count(|l| l.success()), count(|l| l.success() && l.from_second_mode))
        };
        // Warm-up, one query with each kind of prior: thread-local latches of the pool are
        // set up on first use. Any other first-use allocation (a path only a later query
        // takes) lands in the measured rounds and fails the test, as it should.
        run(localizer, &tiny.queries[0], priors[0]);
        run(localizer, &tiny.queries[0], priors[1]);
        // Four rounds: well past any allocator that amortises over tens of calls (rayon's
        // injector, which this localizer no longer uses, allocated every 63 calls).
        // `SEMLOC_ALLOC_ROUNDS` lowers it where the test runs emulated (.ci/aarch64: two
        // rounds of the tiny world's 24 queries are still 96 calls per localizer).
        let rounds = std::env::var("SEMLOC_ALLOC_ROUNDS").ok().and_then(|r| r.parse().ok()).unwrap_or(4);
        let region = Region::new(GLOBAL);
        let (mut localized, mut second_looks) = (0, 0);
        for round in 0..rounds {
            for (i, q) in tiny.queries.iter().enumerate() {
                let (l, s) = run(localizer, q, priors[2 * i + round % 2]);
                (localized, second_looks) = (localized + l, second_looks + s);
            }
        }
        let stats = region.change();
        assert_eq!(stats.allocations, 0, "{name}, {threads} threads, {mode:?}: {stats:?}");
        assert_eq!(stats.reallocations, 0, "{name}, {threads} threads, {mode:?}: {stats:?}");
        assert!(localized > 0, "{name}, {mode:?} localized nothing");
        if threads == 2 && mode == Mode::Plain {
            assert!(second_looks > 0, "the measured rounds never took the second look");
        }
    }

    // A drive through the tracker, odometry from the ground truth, with one GNSS fix.
    let mut trackers: Vec<_> = [1, 2]
        .into_iter()
        .map(|threads| {
            let mut config = LocalizerConfig::default();
            config.threads = threads;
            (threads, Tracker::new(Localizer::new(&map, config).unwrap(), TrackerOptions::default()))
        })
        .collect();
    for (threads, tracker) in &mut trackers {
        let drive = |tracker: &mut Tracker<_, _>| {
            tracker.reset();
            let mut previous: Option<Pose> = None;
            for q in &tiny.queries {
                let truth = gt[&q.name];
                let odometry = previous.map(|p| truth.compose(&p.inverse()));
                let gnss = if previous.is_none() { prior_of(&q.name, 5.0) } else { None };
                tracker.track(&Frame { query: common::query(q), odometry, gnss }).unwrap();
                previous = Some(truth);
            }
        };
        drive(tracker);
        let region = Region::new(GLOBAL);
        for _ in 0..3 {
            drive(tracker);
        }
        let stats = region.change();
        assert_eq!(stats.allocations + stats.reallocations, 0, "tracker, {threads} threads: {stats:?}");
    }
}
