//! Localizing a drive, not a photo: frames in order, with the vehicle's odometry between
//! them and, when it has one, a GNSS fix.
//!
//! The [`Tracker`] keeps the last accepted pose and carries it to the next frame with the
//! odometry, its uncertainty growing with the distance travelled; that prediction is the
//! next frame's prior (see [`crate::pipeline::prior`]). A frame that does not localize
//! leaves the prediction in place (dead reckoning), until [`TrackerOptions::max_failures`]
//! frames in a row have failed or the prediction has grown too vague: then the tracker
//! re-initialises from the GNSS fix, or with global retrieval if there is none.
//! Everything is kept by value: no allocation per frame.

use std::ops::Deref;

use glam::{DMat3, DVec3};

use crate::geometry::Pose;
use crate::map::Map;
use crate::pipeline::{Localization, Localizer, Prior, Query, QueryError, Status};

/// How the tracker carries a pose from frame to frame.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub struct TrackerOptions {
    /// Odometry's position error per distance travelled (standard deviation, a fraction of
    /// the distance). Default 0.02: twice the 1 % drift of a good wheel odometry, so that
    /// the gate stays wide enough for a prediction that has drifted more than usual.
    pub drift_per_distance: f64,
    /// Odometry's heading error per distance travelled, radians per map unit. Default
    /// 0.002 (about 1 degree per 10 m).
    pub heading_drift_per_distance: f64,
    /// Smallest position standard deviation of a prediction, map units: an accepted pose is
    /// rarely as certain as its covariance says once carried by odometry. Default 1.
    pub min_sigma: f64,
    /// Smallest orientation standard deviation of a prediction, radians. Default 0.02.
    pub min_rotation_sigma: f64,
    /// A prediction vaguer than this (largest position standard deviation, map units) is
    /// dropped and the tracker re-initialises. Default 60.
    pub max_sigma: f64,
    /// After this many frames in a row that did not localize, the tracker drops its
    /// prediction and re-initialises. Default 8.
    pub max_failures: u32,
}

impl Default for TrackerOptions {
    fn default() -> Self {
        Self {
            drift_per_distance: 0.02,
            heading_drift_per_distance: 0.002,
            min_sigma: 1.0,
            min_rotation_sigma: 0.02,
            max_sigma: 60.0,
            max_failures: 8,
        }
    }
}

/// A tracker option out of its range ([`TrackerOptions::check`]); prints as
/// `"drift_per_distance must be non-negative and finite"`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BadTrackerOption {
    /// The field, as [`TrackerOptions`] names it.
    pub field: &'static str,
    /// What it must be.
    pub requirement: &'static str,
}

impl std::fmt::Display for BadTrackerOption {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} {}", self.field, self.requirement)
    }
}

impl TrackerOptions {
    /// Checks every value (the tracker takes them as given): the drifts and the minimum
    /// sigmas non-negative and finite, `max_sigma` positive and finite.
    pub fn check(&self) -> Result<(), BadTrackerOption> {
        const NON_NEGATIVE: &str = "must be non-negative and finite";
        let non_negative = [
            ("drift_per_distance", self.drift_per_distance),
            ("heading_drift_per_distance", self.heading_drift_per_distance),
            ("min_sigma", self.min_sigma),
            ("min_rotation_sigma", self.min_rotation_sigma),
        ];
        if let Some((field, _)) = non_negative.into_iter().find(|(_, v)| !(*v >= 0.0 && v.is_finite())) {
            return Err(BadTrackerOption { field, requirement: NON_NEGATIVE });
        }
        if !(self.max_sigma > 0.0 && self.max_sigma.is_finite()) {
            return Err(BadTrackerOption { field: "max_sigma", requirement: "must be positive and finite" });
        }
        Ok(())
    }
}

/// One frame of a drive.
#[derive(Clone, Copy, Debug)]
pub struct Frame<'a> {
    /// The frame to localize; a prior in it is ignored (the tracker sets the prior).
    pub query: Query<'a>,
    /// The camera's motion since the previous frame of the same drive, as a relative pose
    /// (COLMAP convention): `x_this = R * x_previous + t` between the two camera frames.
    /// `None` when there is none (the first frame, a gap): the tracker then has no
    /// prediction for this frame.
    pub odometry: Option<Pose>,
    /// A GNSS fix for this frame, in the map frame, if the vehicle has one.
    pub gnss: Option<Prior>,
}

/// Where a frame's prior came from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum PriorSource {
    /// No prior: global retrieval.
    #[default]
    None,
    /// The last accepted pose carried by odometry.
    Odometry,
    /// The frame's GNSS fix (no usable prediction).
    Gnss,
}

/// A tracked frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Tracked {
    /// The localizer's result for the frame.
    pub localization: Localization,
    /// Which prior the frame was localized with.
    pub prior_source: PriorSource,
    /// The odometry prediction for this frame, when there was one (world-to-camera).
    pub predicted: Option<Pose>,
    /// Frames in a row that did not localize, this one included.
    pub failures: u32,
}

/// The carried pose and its uncertainty.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Carried {
    pose: Pose,
    /// Covariance of the camera centre, world frame, map units squared.
    position: DMat3,
    /// Orientation standard deviation, radians.
    rotation_sigma: f64,
}

/// Localizes the frames of one drive in order (see the module docs).
pub struct Tracker<D: AsRef<[u8]>, M: Deref<Target = Map<D>>> {
    localizer: Localizer<D, M>,
    options: TrackerOptions,
    carried: Option<Carried>,
    failures: u32,
}

impl<D: AsRef<[u8]> + Sync, M: Deref<Target = Map<D>>> Tracker<D, M> {
    /// A tracker over `localizer`, with nothing carried yet.
    pub fn new(localizer: Localizer<D, M>, options: TrackerOptions) -> Self {
        Self { localizer, options, carried: None, failures: 0 }
    }

    /// The localizer (for its configuration and kernel).
    pub fn localizer(&mut self) -> &mut Localizer<D, M> {
        &mut self.localizer
    }

    /// Forgets the drive: the next frame starts afresh.
    pub fn reset(&mut self) {
        self.carried = None;
        self.failures = 0;
    }

    /// Localizes the next frame of the drive. A query the localizer refuses (`Err`) leaves
    /// the tracker as it was.
    pub fn track(&mut self, frame: &Frame<'_>) -> Result<Tracked, QueryError> {
        // Without odometry (a gap in the drive) the carried pose belongs to a frame this one
        // cannot be chained to: no prediction, and unless this frame is reported nothing is
        // carried to the next (the failure branch below keeps only a prediction). The state
        // changes only after the localizer has answered, so a refused query changes nothing.
        let predicted = match (self.carried, frame.odometry) {
            (Some(carried), Some(motion)) => predict(&self.options, &carried, &motion),
            _ => None,
        };
        let (prior, prior_source) = match (&predicted, frame.gnss) {
            (Some(p), _) => (Some(p.prior()), PriorSource::Odometry),
            (None, Some(gnss)) => (Some(gnss), PriorSource::Gnss),
            (None, None) => (None, PriorSource::None),
        };
        let query = Query { prior, ..frame.query };
        let localization = self.localizer.localize(&query)?;
        match (localization.status, localization.pose) {
            (Status::Localized, Some(pose)) => {
                self.failures = 0;
                self.carried = Some(self.accepted(&pose, &localization));
            }
            _ => {
                self.failures += 1;
                // Dead reckoning: the prediction stands in for the pose, until too many
                // frames have failed.
                self.carried = predicted.filter(|_| self.failures < self.options.max_failures);
            }
        }
        Ok(Tracked { localization, prior_source, predicted: predicted.map(|p| p.pose), failures: self.failures })
    }

    /// What an accepted pose carries to the next frame: its covariance, floored.
    fn accepted(&self, pose: &Pose, localization: &Localization) -> Carried {
        let o = &self.options;
        let floor = DMat3::from_diagonal(DVec3::splat(o.min_sigma * o.min_sigma));
        let (position, rotation_sigma) = match &localization.covariance {
            Some(c) => (c.position() + floor, c.rotation_sigma_max().max(o.min_rotation_sigma)),
            None => (floor, o.min_rotation_sigma),
        };
        Carried { pose: *pose, position, rotation_sigma }
    }
}

/// The carried pose moved by `motion`, its uncertainty grown with the distance; `None`
/// once it is vaguer than `max_sigma`.
fn predict(o: &TrackerOptions, carried: &Carried, motion: &Pose) -> Option<Carried> {
    let pose = motion.compose(&carried.pose);
    let distance = motion.translation.length();
    let sigma = o.drift_per_distance * distance;
    let position = carried.position + DMat3::from_diagonal(DVec3::splat(sigma * sigma));
    let rotation_sigma = carried.rotation_sigma + o.heading_drift_per_distance * distance;
    let largest = position.x_axis.x.max(position.y_axis.y).max(position.z_axis.z).sqrt();
    let valid = pose.is_finite() && largest <= o.max_sigma;
    valid.then_some(Carried { pose, position, rotation_sigma })
}

impl Carried {
    fn prior(&self) -> Prior {
        Prior::with_covariance(self.pose.center(), self.position).with_rotation(self.pose.rotation, self.rotation_sigma)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DQuat;

    #[test]
    fn options_are_checked_field_by_field() {
        assert_eq!(TrackerOptions::default().check(), Ok(()));
        type Change = fn(&mut TrackerOptions);
        let bad: [(Change, &str); 5] = [
            (|o| o.drift_per_distance = -1.0, "drift_per_distance"),
            (|o| o.heading_drift_per_distance = f64::NAN, "heading_drift_per_distance"),
            (|o| o.min_sigma = f64::INFINITY, "min_sigma"),
            (|o| o.min_rotation_sigma = -0.1, "min_rotation_sigma"),
            (|o| o.max_sigma = 0.0, "max_sigma"),
        ];
        for (change, field) in bad {
            let mut o = TrackerOptions::default();
            change(&mut o);
            let bad = o.check().unwrap_err();
            assert_eq!(bad.field, field, "{bad}");
        }
    }

    #[test]
    fn a_prediction_composes_the_motion_and_grows_with_distance() {
        let options = TrackerOptions::default();
        let start = Pose::from_center(DQuat::IDENTITY, DVec3::ZERO);
        let carried = Carried { pose: start, position: DMat3::from_diagonal(DVec3::splat(1.0)), rotation_sigma: 0.02 };
        // The camera moves 10 m along its optical axis: x_new = x_old - (0, 0, 10).
        let motion = Pose::new(DQuat::IDENTITY, DVec3::new(0.0, 0.0, -10.0));
        let next = predict(&options, &carried, &motion).unwrap();
        assert!((next.pose.center() - DVec3::new(0.0, 0.0, 10.0)).length() < 1e-12);
        assert!((next.position.x_axis.x - (1.0 + 0.2 * 0.2)).abs() < 1e-12);
        assert!((next.rotation_sigma - 0.04).abs() < 1e-12);
        // Far enough and the prediction is dropped.
        let far = Pose::new(DQuat::IDENTITY, DVec3::new(0.0, 0.0, -4000.0));
        assert!(predict(&options, &carried, &far).is_none());
    }
}
