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
    #[error(
        "camera model {0} is not supported by semloc (supported: SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV, FULL_OPENCV, SIMPLE_RADIAL_FISHEYE, RADIAL_FISHEYE, OPENCV_FISHEYE)"
    )]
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
            return Err(CameraError::ParamCount {
                model: model.name(),
                expected: model.num_params(),
                got: params.len(),
            });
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

    /// Whether the model is one of COLMAP's fisheye models, whose distortion acts on the
    /// angle `theta = atan(r)` off the optical axis rather than on `r = |(x/z, y/z)|`.
    pub fn is_fisheye(&self) -> bool {
        matches!(
            self.model,
            CameraModelId::SimpleRadialFisheye | CameraModelId::RadialFisheye | CameraModelId::OpenCvFisheye
        )
    }

    /// Projects a point in the camera frame (`x_cam = R * X + t`, +Z forward) to pixel
    /// coordinates, applying the model's distortion exactly as COLMAP's `ImgFromCam`.
    /// `None` when the point is not in front of the camera (`z < f64::EPSILON`, COLMAP's
    /// test), not finite, or the result is not finite.
    pub fn project(&self, p_cam: glam::DVec3) -> Option<glam::DVec2> {
        if !(p_cam.z >= f64::EPSILON) || !p_cam.is_finite() {
            return None;
        }
        self.pixel_from_normalized(glam::DVec2::new(p_cam.x / p_cam.z, p_cam.y / p_cam.z))
    }

    /// Maps undistorted normalized image coordinates `(x/z, y/z)` to a pixel (distortion,
    /// then focal lengths and principal point). `None` if the result is not finite.
    pub fn pixel_from_normalized(&self, normalized: glam::DVec2) -> Option<glam::DVec2> {
        if !normalized.is_finite() {
            return None;
        }
        let (mut u, mut v) = (normalized.x, normalized.y);
        if self.is_fisheye() {
            // COLMAP's FisheyeFromNormal: scale the normalized point to length theta.
            let r = (u * u + v * v).sqrt();
            if r > f64::EPSILON {
                let scale = r.atan() / r;
                u *= scale;
                v *= scale;
            }
        }
        let (du, dv) = distortion(self.model, self.extra_params(), u, v);
        let [fx, fy] = self.focal_xy();
        let [cx, cy] = self.principal_point();
        let pixel = glam::DVec2::new(fx * (u + du) + cx, fy * (v + dv) + cy);
        pixel.is_finite().then_some(pixel)
    }

    /// Maps a pixel to undistorted normalized image coordinates `(x/z, y/z)`, inverting the
    /// distortion with COLMAP's iterative undistortion (Newton steps with a trust region).
    /// `None` when the pixel is not finite, the iteration does not converge, or (fisheye
    /// models) the pixel lies at or beyond 90 degrees off-axis, where `x/z` does not exist.
    pub fn normalized_from_pixel(&self, pixel: glam::DVec2) -> Option<glam::DVec2> {
        if !pixel.is_finite() {
            return None;
        }
        let [fx, fy] = self.focal_xy();
        let [cx, cy] = self.principal_point();
        let lifted = glam::DVec2::new((pixel.x - cx) / fx, (pixel.y - cy) / fy);
        let undistorted = match self.model {
            CameraModelId::SimplePinhole | CameraModelId::Pinhole => lifted,
            _ => iterative_undistortion(self.model, self.extra_params(), lifted)?,
        };
        let normalized = if self.is_fisheye() {
            // COLMAP's NormalFromFisheye: the point's length is theta; x/z = tan(theta).
            // COLMAP leaves the point unscaled when theta * cos(theta) <= eps (theta at or
            // past 90 degrees), which is not a valid x/z; semloc refuses such pixels instead.
            let theta = undistorted.length();
            let theta_cos_theta = theta * theta.cos();
            if theta_cos_theta > f64::EPSILON {
                undistorted * (theta.sin() / theta_cos_theta)
            } else if theta <= f64::EPSILON {
                undistorted
            } else {
                return None;
            }
        } else {
            undistorted
        };
        normalized.is_finite().then_some(normalized)
    }

    /// Unprojects a pixel to a unit bearing vector in the camera frame (+Z forward).
    /// `None` when the pixel is not finite or undistortion does not converge (see
    /// [`Camera::normalized_from_pixel`]).
    pub fn unproject(&self, pixel: glam::DVec2) -> Option<glam::DVec3> {
        let n = self.normalized_from_pixel(pixel)?;
        let bearing = glam::DVec3::new(n.x, n.y, 1.0).normalize();
        bearing.is_finite().then_some(bearing)
    }

    /// The range `[x_lo, x_hi]` of undistorted normalized `x/z` beyond which no point can
    /// land in the image's columns: `x/z < x_lo` projects left of column 0 and
    /// `x/z >= x_hi` at or right of column `width`. Exact where the distortion never pulls
    /// a point towards the principal point (no distortion, or radial terms all at least
    /// zero: the column is `fx x (1 + radial) + cx`, at least as far out as the pinhole's)
    /// and the principal point lies inside the image; `None` for every other camera
    /// (tangential or fisheye terms, barrel distortion), which the caller must not bound.
    pub fn column_bounds(&self) -> Option<[f64; 2]> {
        let radial_terms = match self.model {
            CameraModelId::SimplePinhole | CameraModelId::Pinhole => 0,
            CameraModelId::SimpleRadial => 1,
            CameraModelId::Radial => 2,
            _ => return None,
        };
        let extra = self.extra_params();
        if extra.iter().take(radial_terms).any(|k| !(*k >= 0.0)) {
            return None;
        }
        let (fx, cx, width) = (self.focal_xy()[0], self.principal_point()[0], f64::from(self.width));
        let bounds = [-cx / fx, (width - cx) / fx];
        (fx > 0.0 && cx > 0.0 && cx < width && bounds.iter().all(|b| b.is_finite())).then_some(bounds)
    }

    /// The distortion parameters (COLMAP's "extra params"), in COLMAP order.
    fn extra_params(&self) -> &[f64] {
        let start = match self.model {
            CameraModelId::SimplePinhole
            | CameraModelId::SimpleRadial
            | CameraModelId::Radial
            | CameraModelId::SimpleRadialFisheye
            | CameraModelId::RadialFisheye => 3,
            _ => 4,
        };
        &self.params[start..self.model.num_params().max(start)]
    }
}

/// The scalar operations the distortion functions need, so the same code evaluates values
/// (`f64`) and their derivatives (`Dual2`, forward-mode automatic differentiation, in the
/// role ceres' `Jet` plays in COLMAP's undistortion).
trait Scalar:
    Copy
    + std::ops::Add<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Mul<Output = Self>
    + std::ops::Div<Output = Self>
{
    fn constant(value: f64) -> Self;
}

impl Scalar for f64 {
    #[inline]
    fn constant(value: f64) -> Self {
        value
    }
}

/// A value with its gradient with respect to two variables.
#[derive(Clone, Copy, Debug)]
struct Dual2 {
    value: f64,
    grad: [f64; 2],
}

impl Dual2 {
    fn variable(value: f64, index: usize) -> Self {
        let mut grad = [0.0; 2];
        grad[index] = 1.0;
        Self { value, grad }
    }
}

impl Scalar for Dual2 {
    #[inline]
    fn constant(value: f64) -> Self {
        Self { value, grad: [0.0; 2] }
    }
}

impl std::ops::Add for Dual2 {
    type Output = Self;
    #[inline]
    fn add(self, o: Self) -> Self {
        Self { value: self.value + o.value, grad: [self.grad[0] + o.grad[0], self.grad[1] + o.grad[1]] }
    }
}

impl std::ops::Sub for Dual2 {
    type Output = Self;
    #[inline]
    fn sub(self, o: Self) -> Self {
        Self { value: self.value - o.value, grad: [self.grad[0] - o.grad[0], self.grad[1] - o.grad[1]] }
    }
}

impl std::ops::Mul for Dual2 {
    type Output = Self;
    #[inline]
    fn mul(self, o: Self) -> Self {
        Self {
            value: self.value * o.value,
            grad: [self.grad[0] * o.value + self.value * o.grad[0], self.grad[1] * o.value + self.value * o.grad[1]],
        }
    }
}

impl std::ops::Div for Dual2 {
    type Output = Self;
    #[inline]
    fn div(self, o: Self) -> Self {
        let inv = 1.0 / o.value;
        let value = self.value * inv;
        Self { value, grad: [(self.grad[0] - value * o.grad[0]) * inv, (self.grad[1] - value * o.grad[1]) * inv] }
    }
}

/// COLMAP's `Distortion(extra_params, u, v) -> (du, dv)`: the offset added to the
/// undistorted point (in the normalized plane, or in COLMAP's theta-scaled "fisheye" plane
/// for the fisheye models). Parameter order as in `colmap/sensor/models.h`.
fn distortion<T: Scalar>(model: CameraModelId, extra: &[f64], u: T, v: T) -> (T, T) {
    let k = |i: usize| T::constant(extra.get(i).copied().unwrap_or(0.0));
    let two = T::constant(2.0);
    let one = T::constant(1.0);
    let zero = T::constant(0.0);
    let u2 = u * u;
    let v2 = v * v;
    let uv = u * v;
    let r2 = u2 + v2;
    match model {
        CameraModelId::SimplePinhole | CameraModelId::Pinhole => (zero, zero),
        // k: radial = k r^2 (SIMPLE_RADIAL on r, SIMPLE_RADIAL_FISHEYE on theta).
        CameraModelId::SimpleRadial | CameraModelId::SimpleRadialFisheye => {
            let radial = k(0) * r2;
            (u * radial, v * radial)
        }
        // k1, k2: radial = k1 r^2 + k2 r^4.
        CameraModelId::Radial | CameraModelId::RadialFisheye => {
            let radial = k(0) * r2 + k(1) * r2 * r2;
            (u * radial, v * radial)
        }
        // k1, k2, p1, p2: radial plus tangential.
        CameraModelId::OpenCv => {
            let radial = k(0) * r2 + k(1) * r2 * r2;
            (
                u * radial + two * k(2) * uv + k(3) * (r2 + two * u2),
                v * radial + two * k(3) * uv + k(2) * (r2 + two * v2),
            )
        }
        // k1, k2, k3, k4 on theta: radial = k1 t^2 + k2 t^4 + k3 t^6 + k4 t^8.
        CameraModelId::OpenCvFisheye => {
            let t4 = r2 * r2;
            let t6 = t4 * r2;
            let t8 = t4 * t4;
            let radial = k(0) * r2 + k(1) * t4 + k(2) * t6 + k(3) * t8;
            (u * radial, v * radial)
        }
        // k1, k2, p1, p2, k3, k4, k5, k6: rational radial plus tangential.
        CameraModelId::FullOpenCv => {
            let r4 = r2 * r2;
            let r6 = r4 * r2;
            let radial = (one + k(0) * r2 + k(1) * r4 + k(4) * r6) / (one + k(5) * r2 + k(6) * r4 + k(7) * r6);
            (
                u * radial + two * k(2) * uv + k(3) * (r2 + two * u2) - u,
                v * radial + two * k(3) * uv + k(2) * (r2 + two * v2) - v,
            )
        }
        // Unsupported models never reach here (Camera::new refuses them).
        CameraModelId::Fov | CameraModelId::ThinPrismFisheye | CameraModelId::RadTanThinPrismFisheye => (zero, zero),
    }
}

/// Inverts `p + distortion(p) = distorted` for `p`, as COLMAP's `IterativeUndistortion`:
/// at most 100 Newton steps with the exact 2x2 Jacobian, each step clipped to a trust
/// region of radius `max(0.1 |p|, 0.1)`, converged once a step's squared norm is below
/// `1e-10`. `None` if it does not converge or the Jacobian is singular.
fn iterative_undistortion(model: CameraModelId, extra: &[f64], distorted: glam::DVec2) -> Option<glam::DVec2> {
    const NUM_ITERATIONS: usize = 100;
    const MIN_STEP_SQUARED_NORM: f64 = 1e-10;
    const REL_STEP_RADIUS: f64 = 0.1;
    const STEP_RADIUS: f64 = 0.1;
    let mut x = distorted;
    for _ in 0..NUM_ITERATIONS {
        let (du, dv) = distortion(model, extra, Dual2::variable(x.x, 0), Dual2::variable(x.y, 1));
        let j00 = du.grad[0] + 1.0;
        let j01 = du.grad[1];
        let j10 = dv.grad[0];
        let j11 = dv.grad[1] + 1.0;
        let rx = x.x + du.value - distorted.x;
        let ry = x.y + dv.value - distorted.y;
        let det = j00 * j11 - j01 * j10;
        if !(det.abs() > f64::MIN_POSITIVE) || !det.is_finite() {
            return None;
        }
        let mut step = glam::DVec2::new((j11 * rx - j01 * ry) / det, (j00 * ry - j10 * rx) / det);
        let radius_sqr = (x.length_squared() * REL_STEP_RADIUS * REL_STEP_RADIUS).max(STEP_RADIUS * STEP_RADIUS);
        let step_sqr = step.length_squared();
        if !step_sqr.is_finite() {
            return None;
        }
        if step_sqr > radius_sqr {
            step *= (radius_sqr / step_sqr).sqrt();
        }
        x -= step;
        if step.length_squared() < MIN_STEP_SQUARED_NORM {
            return Some(x);
        }
    }
    None
}
