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
    ParamCount {
        /// The model's name.
        model: &'static str,
        /// Parameters the model takes.
        expected: usize,
        /// Parameters given.
        got: usize,
    },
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

impl Camera {
    /// Builds a camera, checking the parameter count, finiteness, a positive focal length
    /// and a non-zero image size. Models semloc cannot use are refused with
    /// [`CameraError::UnsupportedModel`].
    pub fn new(model: CameraModelId, width: u32, height: u32, params: &[f64]) -> Result<Self, CameraError> {
        if !model.is_supported() {
            return Err(CameraError::UnsupportedModel(model.name()));
        }
        if params.len() != model.num_params() {
            return Err(CameraError::ParamCount { model: model.name(), expected: model.num_params(), got: params.len() });
        }
        if width == 0 || height == 0 {
            return Err(CameraError::Invalid("zero image size"));
        }
        if !params.iter().all(|p| p.is_finite()) {
            return Err(CameraError::Invalid("non-finite parameter"));
        }
        let mut stored = [0.0; MAX_CAMERA_PARAMS];
        stored[..params.len()].copy_from_slice(params);
        let camera = Camera { model, width, height, params: stored };
        if camera.focal_xy().iter().any(|f| *f <= 0.0) {
            return Err(CameraError::Invalid("non-positive focal length"));
        }
        Ok(camera)
    }

    /// The model's parameters (COLMAP order).
    pub fn params(&self) -> &[f64] {
        &self.params[..self.model.num_params()]
    }

    /// Focal lengths `(fx, fy)` in pixels.
    pub fn focal_xy(&self) -> [f64; 2] {
        let p = &self.params;
        match self.model {
            CameraModelId::SimplePinhole
            | CameraModelId::SimpleRadial
            | CameraModelId::Radial
            | CameraModelId::SimpleRadialFisheye
            | CameraModelId::RadialFisheye => [p[0], p[0]],
            _ => [p[0], p[1]],
        }
    }

    /// Mean focal length in pixels (converts pixel thresholds to normalized ones).
    pub fn mean_focal(&self) -> f64 {
        let [fx, fy] = self.focal_xy();
        0.5 * (fx + fy)
    }

    /// Principal point `(cx, cy)` in pixels.
    pub fn principal_point(&self) -> [f64; 2] {
        let p = &self.params;
        match self.model {
            CameraModelId::SimplePinhole
            | CameraModelId::SimpleRadial
            | CameraModelId::Radial
            | CameraModelId::SimpleRadialFisheye
            | CameraModelId::RadialFisheye => [p[1], p[2]],
            _ => [p[2], p[3]],
        }
    }

    /// Projects a point in the camera frame to pixel coordinates. `None` when the point is
    /// not in front of the camera or the result is not finite.
    ///
    /// NOTE: distortion is applied by the geometry core; this skeleton handles the
    /// pinhole part only.
    pub fn project(&self, p_cam: glam::DVec3) -> Option<glam::DVec2> {
        if !(p_cam.z > 0.0) {
            return None;
        }
        let [fx, fy] = self.focal_xy();
        let [cx, cy] = self.principal_point();
        let px = glam::DVec2::new(fx * p_cam.x / p_cam.z + cx, fy * p_cam.y / p_cam.z + cy);
        px.is_finite().then_some(px)
    }

    /// Unprojects a pixel to a unit bearing vector in the camera frame. `None` when the
    /// pixel is not finite or undistortion does not converge.
    ///
    /// NOTE: undistortion is added by the geometry core; this skeleton handles the
    /// pinhole part only.
    pub fn unproject(&self, pixel: glam::DVec2) -> Option<glam::DVec3> {
        if !pixel.is_finite() {
            return None;
        }
        let [fx, fy] = self.focal_xy();
        let [cx, cy] = self.principal_point();
        Some(glam::DVec3::new((pixel.x - cx) / fx, (pixel.y - cy) / fy, 1.0).normalize())
    }
}
