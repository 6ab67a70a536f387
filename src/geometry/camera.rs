//! Camera models with COLMAP's ids, names, parameter order and conventions.
//!
//! Pixel coordinates follow COLMAP: the top-left corner of the image is `(0, 0)`, so the
//! centre of the top-left pixel is `(0.5, 0.5)`. A camera maps a point in the camera frame
//! (`x_cam = R * X + t`, +Z forward, +X right, +Y down) to a pixel.

use thiserror::Error;

/// The largest parameter count of any COLMAP model (RAD_TAN_THIN_PRISM_FISHEYE).
pub const MAX_CAMERA_PARAMS: usize = 16;

/// COLMAP's camera model ids (`colmap/sensor/models.h`), as stored in `cameras.bin`
/// and in the `cameras` table of `database.db`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum CameraModelId {
    /// `f, cx, cy`
    SimplePinhole = 0,
    /// `fx, fy, cx, cy`
    Pinhole = 1,
    /// `f, cx, cy, k`
    SimpleRadial = 2,
    /// `f, cx, cy, k1, k2`
    Radial = 3,
    /// `fx, fy, cx, cy, k1, k2, p1, p2`
    OpenCv = 4,
    /// `fx, fy, cx, cy, k1, k2, k3, k4`
    OpenCvFisheye = 5,
    /// `fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6`
    FullOpenCv = 6,
    /// `fx, fy, cx, cy, omega` (parsed, not usable by semloc)
    Fov = 7,
    /// `f, cx, cy, k`
    SimpleRadialFisheye = 8,
    /// `f, cx, cy, k1, k2`
    RadialFisheye = 9,
    /// `fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, sx1, sy1` (parsed, not usable by semloc)
    ThinPrismFisheye = 10,
    /// `fx, fy, cx, cy, k0..k5, p0, p1, s0..s3` (parsed, not usable by semloc)
    RadTanThinPrismFisheye = 11,
}

/// All models, in id order.
pub const ALL_CAMERA_MODELS: [CameraModelId; 12] = [
    CameraModelId::SimplePinhole,
    CameraModelId::Pinhole,
    CameraModelId::SimpleRadial,
    CameraModelId::Radial,
    CameraModelId::OpenCv,
    CameraModelId::OpenCvFisheye,
    CameraModelId::FullOpenCv,
    CameraModelId::Fov,
    CameraModelId::SimpleRadialFisheye,
    CameraModelId::RadialFisheye,
    CameraModelId::ThinPrismFisheye,
    CameraModelId::RadTanThinPrismFisheye,
];

impl CameraModelId {
    /// The model for a COLMAP model id, if it is one.
    pub fn from_id(id: i64) -> Option<Self> {
        ALL_CAMERA_MODELS.iter().copied().find(|m| *m as i64 == id)
    }

    /// The model for a COLMAP model name such as `"SIMPLE_RADIAL"`.
    pub fn from_name(name: &str) -> Option<Self> {
        ALL_CAMERA_MODELS.iter().copied().find(|m| m.name() == name)
    }

    /// COLMAP's name of the model.
    pub fn name(self) -> &'static str {
        match self {
            Self::SimplePinhole => "SIMPLE_PINHOLE",
            Self::Pinhole => "PINHOLE",
            Self::SimpleRadial => "SIMPLE_RADIAL",
            Self::Radial => "RADIAL",
            Self::OpenCv => "OPENCV",
            Self::OpenCvFisheye => "OPENCV_FISHEYE",
            Self::FullOpenCv => "FULL_OPENCV",
            Self::Fov => "FOV",
            Self::SimpleRadialFisheye => "SIMPLE_RADIAL_FISHEYE",
            Self::RadialFisheye => "RADIAL_FISHEYE",
            Self::ThinPrismFisheye => "THIN_PRISM_FISHEYE",
            Self::RadTanThinPrismFisheye => "RAD_TAN_THIN_PRISM_FISHEYE",
        }
    }

    /// Number of parameters COLMAP stores for the model.
    pub fn num_params(self) -> usize {
        match self {
            Self::SimplePinhole => 3,
            Self::Pinhole => 4,
            Self::SimpleRadial => 4,
            Self::Radial => 5,
            Self::OpenCv => 8,
            Self::OpenCvFisheye => 8,
            Self::FullOpenCv => 12,
            Self::Fov => 5,
            Self::SimpleRadialFisheye => 4,
            Self::RadialFisheye => 5,
            Self::ThinPrismFisheye => 12,
            Self::RadTanThinPrismFisheye => 16,
        }
    }

    /// Whether semloc can project and unproject with this model.
    pub fn is_supported(self) -> bool {
        !matches!(self, Self::Fov | Self::ThinPrismFisheye | Self::RadTanThinPrismFisheye)
    }
}

/// Why a camera could not be built.
#[derive(Clone, Debug, Error, PartialEq)]
pub enum CameraError {
    /// The model is parsed but semloc cannot use it.
    #[error("camera model {0} is not supported by semloc (supported: SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV, FULL_OPENCV, SIMPLE_RADIAL_FISHEYE, RADIAL_FISHEYE, OPENCV_FISHEYE)")]
    UnsupportedModel(&'static str),
    /// Unknown COLMAP model id.
    #[error("unknown camera model id {0}")]
    UnknownModelId(i64),
    /// The parameter count does not match the model.
    #[error("camera model {model} takes {expected} parameters, got {got}")]
    ParamCount { model: &'static str, expected: usize, got: usize },
    /// A parameter or the image size is not usable (non-finite, non-positive focal, zero size).
    #[error("invalid camera: {0}")]
    Invalid(&'static str),
}

/// An intrinsic camera: model, image size in pixels, and COLMAP-ordered parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// The COLMAP model.
    pub model: CameraModelId,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Parameters in COLMAP order; entries past `model.num_params()` are zero.
    pub params: [f64; MAX_CAMERA_PARAMS],
}
