//! Position priors and the sequential tracker on the tiny world: a correct prior never
//! costs a query its pose, a pose agreeing with its prior is judged by the prior's
//! threshold, a prior 200 m off never produces a wrong pose, results do not depend on the
//! thread count, and a drive recovers after a run of dark frames.

mod common;

use std::collections::HashMap;

use glam::DVec3;
use semloc::geometry::Pose;
use semloc::pipeline::{Localizer, LocalizerConfig, Prior, Query, Status};
use semloc::rng::SplitMix64;
use semloc::tracker::{Frame, PriorSource, Tracker, TrackerOptions};

fn gt() -> HashMap<String, Pose> {
    let path = common::tiny().data.join("gt_poses.txt");
    map_tools::import::text::read_poses(&path).expect("tiny gt").into_iter().collect()
}

fn correct(pose: &Pose, truth: &Pose) -> bool {
    pose.position_error(truth) <= 5.0 && pose.rotation_error_deg(truth) <= 10.0
}

fn config(threads: usize) -> LocalizerConfig {
    let mut config = LocalizerConfig::default();
    config.threads = threads;
    config
}

/// A GNSS-like fix at the true centre plus `offset` and noise of `sigma` (seeded).
fn fix(truth: &Pose, offset: DVec3, sigma: f64, rng: &mut SplitMix64, up: DVec3) -> Prior {
    let noise = DVec3::new(rng.normal(), rng.normal(), rng.normal() * 0.3) * sigma;
    Prior::position(truth.center() + offset + noise, sigma, sigma, up)
}

fn up(map: &semloc::map::Map<semloc::map::MappedFile>) -> DVec3 {
    let u = map.meta().up;
    DVec3::new(u[0].get().into(), u[1].get().into(), u[2].get().into())
}

#[test]
fn a_correct_prior_never_makes_a_localized_query_fail() {
    let tiny = common::tiny();
    let map = tiny.map();
    let gt = gt();
    let mut localizer = Localizer::new(&map, config(2)).unwrap();
    let mut rng = SplitMix64::new(11);
    let (mut checked, mut gated) = (0, 0);
    for q in &tiny.queries {
        let truth = &gt[&q.name];
        let plain = localizer.localize(&q.as_query()).unwrap();
        let prior = fix(truth, DVec3::ZERO, 5.0, &mut rng, up(&map));
        let with = localizer.localize(&Query { prior: Some(prior), ..q.as_query() }).unwrap();
        let outcome = with.prior.expect("the result says what the prior did");
        assert!(outcome.gated_images > 0, "{}: the gate around the true position holds images", q.name);
        if plain.pose.is_some_and(|p| correct(&p, truth)) {
            checked += 1;
            let pose = with.pose.unwrap_or_else(|| panic!("{}: localized without the prior, not with it", q.name));
            assert!(correct(&pose, truth), "{}: the prior moved a correct pose", q.name);
            assert!(outcome.agrees && !outcome.fell_back, "{}: {outcome:?}", q.name);
            gated += 1;
        }
    }
    assert!(checked >= 12, "only {checked} queries localized without a prior");
    assert_eq!(gated, checked);
}

/// A pose that agrees with its prior is judged by the prior's threshold, in place of the
/// general one; a query without a prior, or a pose that disagrees with it, by the general one.
#[test]
fn a_pose_agreeing_with_its_prior_is_judged_by_the_priors_threshold() {
    let tiny = common::tiny();
    let map = tiny.map();
    let gt = gt();
    let mut rng = SplitMix64::new(13);
    let with_thresholds = |general: f64, prior: f64| {
        let mut c = config(1);
        c.min_confidence = general;
        c.prior.min_confidence = prior;
        Localizer::new(&map, c).unwrap()
    };
    let (mut lenient_prior, mut strict_prior) = (with_thresholds(1.0, 0.0), with_thresholds(0.0, 1.0));
    let mut agreeing = 0;
    for q in &tiny.queries {
        let prior = fix(&gt[&q.name], DVec3::ZERO, 5.0, &mut rng, up(&map));
        let query = Query { prior: Some(prior), ..q.as_query() };
        let (lenient, strict) = (lenient_prior.localize(&query).unwrap(), strict_prior.localize(&query).unwrap());
        let without = lenient_prior.localize(&q.as_query()).unwrap();
        assert_eq!(without.success(), without.estimate.is_some() && without.confidence >= 1.0, "{}", q.name);
        let outcome = lenient.prior.unwrap();
        if lenient.estimate.is_none() {
            continue;
        }
        if outcome.agrees {
            agreeing += 1;
            assert!(lenient.success(), "{}: {:?} at a prior threshold of 0", q.name, lenient.status);
            assert_eq!(strict.success(), strict.confidence >= 1.0, "{}: the general threshold applied", q.name);
        } else {
            assert_eq!(lenient.success(), lenient.confidence >= 1.0, "{}: {outcome:?}", q.name);
        }
    }
    assert!(agreeing >= 12, "only {agreeing} poses agreed with their prior");
    let mut bad = config(1);
    bad.prior.min_confidence = 1.5;
    let err = Localizer::new(&map, bad).err().expect("refused").to_string();
    assert!(err.contains("prior.min_confidence must be in [0, 1]"), "{err}");
}

#[test]
fn a_prior_200_m_off_does_not_produce_a_wrong_pose() {
    let tiny = common::tiny();
    let map = tiny.map();
    let gt = gt();
    let mut localizer = Localizer::new(&map, config(2)).unwrap();
    let mut rng = SplitMix64::new(12);
    let mut fell_back = 0;
    for q in &tiny.queries {
        let truth = &gt[&q.name];
        // 200 m along the ground, in a direction that changes with the query.
        let angle = rng.next_f64() * std::f64::consts::TAU;
        let up = up(&map);
        let side = up.any_orthonormal_vector();
        let along = (side * angle.cos() + up.cross(side) * angle.sin()) * 200.0;
        let prior = fix(truth, along, 5.0, &mut rng, up);
        let result = localizer.localize(&Query { prior: Some(prior), ..q.as_query() }).unwrap();
        let outcome = result.prior.unwrap();
        fell_back += outcome.fell_back as usize;
        if let Some(pose) = result.pose {
            assert!(correct(&pose, truth), "{}: a wrong pose from a wrong prior ({outcome:?})", q.name);
            assert!(outcome.fell_back, "{}: a pose 200 m from the prior came from the gated run", q.name);
        } else {
            assert_ne!(result.status, Status::Localized);
        }
    }
    assert!(fell_back > 0, "the wrong prior never triggered the fallback");
}

#[test]
fn results_with_priors_are_the_same_at_one_and_two_threads() {
    let tiny = common::tiny();
    let map = tiny.map();
    let gt = gt();
    let mut one = Localizer::new(&map, config(1)).unwrap();
    let mut two = Localizer::new(&map, config(2)).unwrap();
    let mut rng = SplitMix64::new(13);
    for q in &tiny.queries {
        let prior = fix(&gt[&q.name], DVec3::ZERO, 8.0, &mut rng, up(&map));
        let query = Query { prior: Some(prior), ..q.as_query() };
        let (a, b) = (one.localize(&query).unwrap(), two.localize(&query).unwrap());
        assert_eq!(a.pose, b.pose, "{}", q.name);
        assert_eq!(a.prior, b.prior, "{}", q.name);
        assert_eq!(a.confidence.to_bits(), b.confidence.to_bits(), "{}", q.name);
    }
}

#[test]
fn a_drive_recovers_after_a_run_of_dark_frames() {
    let tiny = common::tiny();
    let map = tiny.map();
    let gt = gt();
    let mut tracker = Tracker::new(Localizer::new(&map, config(2)).unwrap(), TrackerOptions::default());
    // The day drive in order; frames 4..7 are dark: their descriptors are replaced by
    // noise, so they match nothing.
    let drive: Vec<_> = tiny.queries.iter().filter(|q| q.name.contains("OC-summer")).collect();
    assert!(drive.len() >= 10);
    let mut rng = SplitMix64::new(14);
    let mut previous: Option<&Pose> = None;
    let mut localized_after_dark = 0;
    for (i, q) in drive.iter().enumerate() {
        let truth = &gt[&q.name];
        // Odometry from the ground truth between consecutive frames.
        let odometry = previous.map(|p| truth.compose(&p.inverse()));
        let dark: Vec<u8>;
        let mut query = q.as_query();
        if (4..8).contains(&i) {
            dark = (0..q.descriptors.len()).map(|_| rng.below(256) as u8).collect();
            query.descriptors = &dark;
        }
        let tracked = tracker.track(&Frame { query, odometry, gnss: None }).unwrap();
        if (4..8).contains(&i) {
            assert_ne!(tracked.localization.status, Status::Localized, "frame {i} is dark");
            assert!(tracked.predicted.is_some(), "frame {i}: dead reckoning carries the pose");
        }
        if i >= 8 {
            assert_eq!(tracked.prior_source, PriorSource::Odometry, "frame {i}");
            if let Some(pose) = tracked.localization.pose {
                assert!(correct(&pose, truth), "frame {i}");
                localized_after_dark += 1;
            }
        }
        previous = Some(truth);
    }
    assert!(localized_after_dark >= 2, "the drive did not recover: {localized_after_dark}");
}
