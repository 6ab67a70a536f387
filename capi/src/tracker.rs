//! Tracker handles: a drive's frames localized in order, the last accepted pose carried
//! by the vehicle's odometry as the next frame's prior (the runtime's `Tracker`).

use std::sync::Arc;

use runtime::map::Map;
use runtime::tracker::{Frame, PriorSource, Tracker, TrackerOptions};
use runtime::{Localizer, MappedFile, Pose};

use super::boundary;
use super::config::semloc_config;
use super::error::{Error, Invalid, semloc_status};
use super::ffi_ptr;
use super::map::semloc_map;
use super::query::{self, semloc_query};
use super::result::{semloc_pose, semloc_result};

/// How a tracker carries a pose from frame to frame. Start from
/// `semloc_tracker_options_default()`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct semloc_tracker_options {
    /// Odometry's position error per distance travelled (standard deviation, a fraction of
    /// the distance). Default 0.02.
    pub drift_per_distance: f64,
    /// Odometry's heading error per distance travelled, radians per map unit. Default
    /// 0.002 (about 1 degree per 10 m).
    pub heading_drift_per_distance: f64,
    /// Smallest position standard deviation of a prediction, map units. Default 1.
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

impl From<TrackerOptions> for semloc_tracker_options {
    fn from(o: TrackerOptions) -> Self {
        Self {
            drift_per_distance: o.drift_per_distance,
            heading_drift_per_distance: o.heading_drift_per_distance,
            min_sigma: o.min_sigma,
            min_rotation_sigma: o.min_rotation_sigma,
            max_sigma: o.max_sigma,
            max_failures: o.max_failures,
        }
    }
}

impl semloc_tracker_options {
    /// The runtime's options, checked by `TrackerOptions::check`.
    fn runtime_options(&self) -> Result<TrackerOptions, Error> {
        let mut o = TrackerOptions::default();
        o.drift_per_distance = self.drift_per_distance;
        o.heading_drift_per_distance = self.heading_drift_per_distance;
        o.min_sigma = self.min_sigma;
        o.min_rotation_sigma = self.min_rotation_sigma;
        o.max_sigma = self.max_sigma;
        o.max_failures = self.max_failures;
        o.check().map_err(Invalid::TrackerOption)?;
        Ok(o)
    }
}

/// The default tracker options (the values `map-tools localize --sequence` uses).
/// Thread-safe.
#[unsafe(no_mangle)]
pub extern "C" fn semloc_tracker_options_default() -> semloc_tracker_options {
    let default = TrackerOptions::default().into();
    boundary::value("semloc_tracker_options_default", default, || default)
}

/// Where a tracked frame's prior came from.
#[repr(u32)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum semloc_prior_source {
    /// No prior: global retrieval.
    #[default]
    SEMLOC_PRIOR_NONE = 0,
    /// The last accepted pose carried by odometry.
    SEMLOC_PRIOR_ODOMETRY = 1,
    /// The frame's GNSS fix (`query->prior`), when there was no usable prediction.
    SEMLOC_PRIOR_GNSS = 2,
}

impl From<PriorSource> for semloc_prior_source {
    fn from(s: PriorSource) -> Self {
        match s {
            PriorSource::None => semloc_prior_source::SEMLOC_PRIOR_NONE,
            PriorSource::Odometry => semloc_prior_source::SEMLOC_PRIOR_ODOMETRY,
            PriorSource::Gnss => semloc_prior_source::SEMLOC_PRIOR_GNSS,
        }
    }
}

/// What the tracker did with one frame, beside its `semloc_result`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct semloc_track_info {
    /// Which prior the frame was localized with.
    pub prior_source: semloc_prior_source,
    /// Whether `predicted` holds the odometry prediction for this frame.
    pub has_predicted: bool,
    /// The last accepted pose carried by the odometry to this frame (world to camera).
    pub predicted: semloc_pose,
    /// Frames in a row that did not localize, this one included (0 when it localized).
    pub failures: u32,
}

/// A tracker (opaque): a localizer of its own, with its workspace and worker threads, and
/// the pose it carries from frame to frame. Use it from one thread at a time, one drive
/// per tracker.
pub struct semloc_tracker {
    tracker: Tracker<MappedFile, Arc<Map<MappedFile>>>,
    /// Label images whose stride is not their width are copied here, row by row.
    labels: Vec<u8>,
}

/// Builds a tracker over `map` with `*config` and `*options` (both copied; `options` NULL:
/// the defaults) and writes its handle to `*out_tracker` (NULL on failure). It sets up a
/// localizer as `semloc_localizer_new` does and holds its own reference to the map. Free it
/// with `semloc_tracker_free`. Statuses: `SEMLOC_INVALID_ARGUMENT` (a configuration or
/// option value out of range), `SEMLOC_SETUP`, `SEMLOC_NULL_PARAMETER`,
/// `SEMLOC_MISALIGNED_POINTER`. Thread-safe.
///
/// # Safety
/// `map` is NULL or a live map handle; `config` is NULL or points to a `semloc_config`;
/// `options` is NULL or points to a `semloc_tracker_options`; `out_tracker` is NULL or
/// valid for a write of a pointer.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn semloc_tracker_new(
    map: *const semloc_map,
    config: *const semloc_config,
    options: *const semloc_tracker_options,
    out_tracker: *mut *mut semloc_tracker,
) -> semloc_status {
    boundary::status("semloc_tracker_new", || {
        ffi_ptr::write(out_tracker, std::ptr::null_mut(), "out_tracker")?;
        let map = ffi_ptr::get(map, "map")?.map.clone();
        let (config, label_pixels) = ffi_ptr::get(config, "config")?.runtime_config()?;
        let options = match options.is_null() {
            true => TrackerOptions::default(),
            false => ffi_ptr::get(options, "options")?.runtime_options()?,
        };
        let tracker = Tracker::new(Localizer::new(map, config)?, options);
        let handle = semloc_tracker { tracker, labels: vec![0; label_pixels] };
        ffi_ptr::write(out_tracker, ffi_ptr::into_handle(handle), "out_tracker")
    })
}

/// Frees a tracker (NULL: nothing): stops its worker threads and releases its workspace
/// and its reference to the map.
///
/// # Safety
/// `tracker` is NULL or a handle from `semloc_tracker_new` not freed yet and not in use by
/// another thread; it is not used again.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn semloc_tracker_free(tracker: *mut semloc_tracker) {
    boundary::value("semloc_tracker_free", (), || ffi_ptr::free_handle(tracker));
}

/// Forgets the drive: the next frame starts afresh, with no prediction (a new drive, or
/// after the vehicle was moved without odometry).
///
/// # Safety
/// `tracker` is NULL or a live tracker handle that no other thread uses during the call.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn semloc_tracker_reset(tracker: *mut semloc_tracker) -> semloc_status {
    boundary::status("semloc_tracker_reset", || {
        ffi_ptr::get_mut(tracker, "tracker")?.tracker.reset();
        Ok(())
    })
}

/// Localizes the next frame of the drive and writes its result to `*out`, as
/// `semloc_localize` does, and, when `info` is not NULL, what the tracker did to `*info`.
///
/// - `odometry`: the camera's motion since the previous frame given to this tracker, as a
///   relative pose in COLMAP's convention, `x_this = R * x_previous + t` between the two
///   camera frames (map units); NULL when there is none (the first frame, a gap): the
///   tracker then drops the pose it carries.
/// - `query->prior`: the frame's GNSS fix, if the vehicle has one (NULL: none). The
///   tracker uses it only when it has no prediction of its own; otherwise the prediction
///   is the prior.
///
/// A frame whose pose is reported is carried to the next frame with its covariance; one
/// that is not leaves the prediction in place (dead reckoning) until
/// `options.max_failures` frames in a row have failed or the prediction is vaguer than
/// `options.max_sigma`. `SEMLOC_OK` whether or not a pose was found; a refused query is
/// `SEMLOC_QUERY` (or an argument status), with an empty result, an empty `*info`, and the
/// tracker unchanged. Does not allocate.
///
/// Not thread-safe on one tracker: one call at a time per tracker.
///
/// # Safety
/// `tracker` is NULL or a live tracker handle that no other thread uses during the call;
/// `query` as for `semloc_localize`; `odometry` is NULL or points to a `semloc_pose`; `out`
/// as for `semloc_localize`; `info` is NULL or valid for a write of a
/// `semloc_track_info`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn semloc_track(
    tracker: *mut semloc_tracker,
    query: *const semloc_query,
    odometry: *const semloc_pose,
    out: *mut semloc_result,
    info: *mut semloc_track_info,
) -> semloc_status {
    boundary::status("semloc_track", || {
        let (candidates, capacity) = ffi_ptr::candidate_buffer(out)?;
        ffi_ptr::write(out, semloc_result::empty(candidates, capacity), "out")?;
        if !info.is_null() {
            ffi_ptr::write(info, semloc_track_info::default(), "info")?;
        }
        let candidate_slots = ffi_ptr::out_slice(candidates, capacity, "out->candidates")?;
        let semloc_tracker { tracker, labels } = ffi_ptr::get_mut(tracker, "tracker")?;
        let query = query::to_runtime(ffi_ptr::get(query, "query")?, labels)?;
        let odometry = match odometry.is_null() {
            true => None,
            false => Some(relative_pose(ffi_ptr::get(odometry, "odometry")?)?),
        };
        let frame = Frame { query, odometry, gnss: query.prior };
        let tracked = tracker.track(&frame)?;
        let mut result = semloc_result::empty(candidates, capacity);
        result.fill(&tracked.localization, candidate_slots);
        ffi_ptr::write(out, result, "out")?;
        if !info.is_null() {
            let predicted = tracked.predicted.as_ref().map(semloc_pose::from);
            let track_info = semloc_track_info {
                prior_source: tracked.prior_source.into(),
                has_predicted: predicted.is_some(),
                predicted: predicted.unwrap_or_default(),
                failures: tracked.failures,
            };
            ffi_ptr::write(info, track_info, "info")?;
        }
        Ok(())
    })
}

/// The odometry step as a runtime pose: a quaternion of any non-zero finite length
/// (normalised) and a finite translation.
fn relative_pose(p: &semloc_pose) -> Result<Pose, Error> {
    Pose::from_wxyz_t(p.quat_wxyz, p.translation).ok_or(Error::Invalid(Invalid::Pose("odometry")))
}
