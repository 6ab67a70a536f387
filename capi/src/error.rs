//! The status every fallible function returns, and the errors behind it.

use std::ffi::CStr;
use std::fmt;

use runtime::geometry::CameraError;
use runtime::tracker::BadTrackerOption;
use runtime::{MapError, QueryError, SetupError};

/// What a call did. The values are stable: new statuses get new values, none is reused.
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum semloc_status {
    /// The call succeeded.
    SEMLOC_OK = 0,
    /// A required pointer is NULL, or an array pointer is NULL with a non-zero length.
    SEMLOC_NULL_PARAMETER = 1,
    /// An argument is out of range: an unknown flag, mode or camera model, a wrong
    /// parameter count, a label stride shorter than the width, a bad configuration value.
    SEMLOC_INVALID_ARGUMENT = 2,
    /// An array or struct pointer is not aligned for its element type.
    SEMLOC_MISALIGNED_POINTER = 3,
    /// A buffer is too short for what it must hold (the label image for its stride and
    /// height, the localizer's label buffer for the image, the text of a pose).
    SEMLOC_INSUFFICIENT_SIZE = 4,
    /// The map file could not be opened or mapped.
    SEMLOC_IO = 10,
    /// The file is not a semloc map, or it is damaged (truncated, a checksum mismatch).
    SEMLOC_MAP_FORMAT = 11,
    /// The map's major format version is not the one this library reads (a map written
    /// by a newer `map-tools pack`).
    SEMLOC_MAP_VERSION = 12,
    /// A localizer could not be set up for the map and configuration (an unsupported
    /// descriptor dimension, a configuration value the runtime refuses, the worker
    /// threads could not start).
    SEMLOC_SETUP = 20,
    /// The runtime refused the query (no features, descriptor bytes that do not match
    /// the keypoints, a keypoint outside the image, no retrieval possible, an invalid
    /// prior, the semantic mode without labels, ...). The localizer is unchanged.
    SEMLOC_QUERY = 30,
    /// A Rust panic was caught at the boundary (a bug in semloc). The handles the call
    /// was given should only be freed.
    SEMLOC_PANIC = 100,
}

use semloc_status::*;

/// Every status, in value order.
const ALL_STATUSES: [semloc_status; 11] = [
    SEMLOC_OK,
    SEMLOC_NULL_PARAMETER,
    SEMLOC_INVALID_ARGUMENT,
    SEMLOC_MISALIGNED_POINTER,
    SEMLOC_INSUFFICIENT_SIZE,
    SEMLOC_IO,
    SEMLOC_MAP_FORMAT,
    SEMLOC_MAP_VERSION,
    SEMLOC_SETUP,
    SEMLOC_QUERY,
    SEMLOC_PANIC,
];

impl semloc_status {
    /// The status's C name, NUL-terminated.
    pub fn c_name(self) -> &'static CStr {
        match self {
            SEMLOC_OK => c"SEMLOC_OK",
            SEMLOC_NULL_PARAMETER => c"SEMLOC_NULL_PARAMETER",
            SEMLOC_INVALID_ARGUMENT => c"SEMLOC_INVALID_ARGUMENT",
            SEMLOC_MISALIGNED_POINTER => c"SEMLOC_MISALIGNED_POINTER",
            SEMLOC_INSUFFICIENT_SIZE => c"SEMLOC_INSUFFICIENT_SIZE",
            SEMLOC_IO => c"SEMLOC_IO",
            SEMLOC_MAP_FORMAT => c"SEMLOC_MAP_FORMAT",
            SEMLOC_MAP_VERSION => c"SEMLOC_MAP_VERSION",
            SEMLOC_SETUP => c"SEMLOC_SETUP",
            SEMLOC_QUERY => c"SEMLOC_QUERY",
            SEMLOC_PANIC => c"SEMLOC_PANIC",
        }
    }

    /// The status with value `value`, if any.
    pub fn from_value(value: u32) -> Option<Self> {
        ALL_STATUSES.into_iter().find(|s| *s as u32 == value)
    }
}

/// Why an argument is out of range.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Invalid {
    /// `semloc_map_open` flags with unknown bits.
    MapFlags(u32),
    /// A `mode` that is none of `SEMLOC_MODE_*`.
    Mode(u32),
    /// A camera model id that is no COLMAP model.
    CameraModel(u32),
    /// A configuration value out of its range.
    Config(&'static str),
    /// A tracker option out of its range.
    TrackerOption(BadTrackerOption),
    /// The label image's stride is shorter than its width.
    LabelStride {
        /// Bytes per row given.
        stride: u32,
        /// Width in pixels.
        width: u32,
    },
    /// A label image of zero width or height.
    LabelSize,
    /// An array whose byte length does not fit the address space.
    ArrayLength(&'static str),
    /// A flag that is neither 0 nor 1.
    Flag(&'static str),
    /// A pose whose quaternion is zero or not finite, or whose translation is not finite.
    Pose(&'static str),
}

impl fmt::Display for Invalid {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Invalid::MapFlags(flags) => write!(f, "unknown map flags {flags:#x} (known: SEMLOC_MAP_VERIFY)"),
            Invalid::Mode(mode) => write!(f, "unknown mode {mode} (SEMLOC_MODE_SEMANTIC, _PLAIN or _RETRIEVAL)"),
            Invalid::CameraModel(id) => write!(f, "unknown camera model id {id} (COLMAP ids 0 to 11)"),
            Invalid::Config(what) => write!(f, "invalid configuration: {what}"),
            Invalid::TrackerOption(bad) => write!(f, "invalid configuration: {bad}"),
            Invalid::LabelStride { stride, width } => {
                write!(f, "label image stride {stride} is shorter than its width {width}")
            }
            Invalid::LabelSize => write!(f, "label image of zero width or height"),
            Invalid::ArrayLength(name) => write!(f, "the length of `{name}` overflows the address space"),
            Invalid::Flag(name) => write!(f, "`{name}` must be 0 or 1"),
            Invalid::Pose(name) => {
                write!(f, "`{name}` is no pose: its quaternion must be non-zero and finite, its translation finite")
            }
        }
    }
}

/// A failed call: the status it returns and the message [`super::semloc_last_error`]
/// gives. Runtime errors are kept as they are (no allocation, they print as the runtime
/// prints them); the ABI's own errors name the function and the parameter.
#[derive(Debug)]
pub enum Error {
    /// A required pointer is NULL.
    Null(&'static str),
    /// A pointer is not aligned for its type.
    Misaligned {
        /// The parameter.
        name: &'static str,
        /// The alignment its type needs.
        align: usize,
    },
    /// An argument is out of range.
    Invalid(Invalid),
    /// A buffer is too short.
    Short {
        /// The buffer.
        name: &'static str,
        /// Bytes needed.
        needed: usize,
        /// Bytes available.
        got: usize,
    },
    /// The runtime could not open the map.
    Map(MapError),
    /// The runtime could not set up the localizer.
    Setup(SetupError),
    /// The runtime refused the query.
    Query(QueryError),
    /// The query's camera is not usable.
    Camera(CameraError),
    /// A panic was caught.
    Panic(String),
}

impl Error {
    /// The status of this error.
    pub fn status(&self) -> semloc_status {
        match self {
            Error::Null(_) => SEMLOC_NULL_PARAMETER,
            Error::Misaligned { .. } => SEMLOC_MISALIGNED_POINTER,
            Error::Invalid(_) | Error::Camera(_) => SEMLOC_INVALID_ARGUMENT,
            Error::Short { .. } => SEMLOC_INSUFFICIENT_SIZE,
            Error::Map(MapError::Io { .. }) => SEMLOC_IO,
            Error::Map(MapError::Version { .. }) => SEMLOC_MAP_VERSION,
            Error::Map(_) => SEMLOC_MAP_FORMAT,
            Error::Setup(_) => SEMLOC_SETUP,
            Error::Query(_) => SEMLOC_QUERY,
            Error::Panic(_) => SEMLOC_PANIC,
        }
    }
}

/// An error with the function it happened in: what the thread's last error holds.
#[derive(Debug)]
pub struct Failure {
    /// The exported function.
    pub function: &'static str,
    /// What went wrong.
    pub error: Error,
}

impl fmt::Display for Failure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let function = self.function;
        match &self.error {
            Error::Null(name) => write!(f, "{function}: `{name}` is NULL"),
            Error::Misaligned { name, align } => {
                write!(f, "{function}: `{name}` is not aligned to {align} bytes")
            }
            Error::Invalid(what) => write!(f, "{function}: {what}"),
            Error::Short { name, needed, got } => {
                write!(f, "{function}: `{name}` holds {got} bytes, {needed} are needed")
            }
            // The runtime's errors exactly as they print.
            Error::Map(e) => e.fmt(f),
            Error::Setup(e) => e.fmt(f),
            Error::Query(e) => e.fmt(f),
            Error::Camera(e) => e.fmt(f),
            Error::Panic(message) => write!(f, "{function}: panic (a bug in semloc, please report it): {message}"),
        }
    }
}

impl From<MapError> for Error {
    fn from(e: MapError) -> Self {
        Error::Map(e)
    }
}

impl From<SetupError> for Error {
    fn from(e: SetupError) -> Self {
        Error::Setup(e)
    }
}

impl From<QueryError> for Error {
    fn from(e: QueryError) -> Self {
        Error::Query(e)
    }
}

impl From<CameraError> for Error {
    fn from(e: CameraError) -> Self {
        Error::Camera(e)
    }
}

impl From<Invalid> for Error {
    fn from(e: Invalid) -> Self {
        Error::Invalid(e)
    }
}
