//! The observation model: which landmarks a camera detects, where their keypoints are,
//! and what their descriptors look like under a condition.
//!
//! A landmark is observed when it is in front of the camera, projects inside the image,
//! faces the camera (incidence below ~78 degrees), lies within its detection range (scaled
//! by the condition), is detected (a condition- and class-dependent probability) and is
//! not occluded: the ray from the camera centre must reach the point's own surface, i.e.
//! hit nothing closer than the point minus a small tolerance. The keypoint is the
//! projection (through `semloc::geometry::Camera::project`) plus noise; the descriptor is
//! the landmark's persistent SIFT-like descriptor plus noise (see `descriptors`). Clutter
//! features (random descriptors at random places) model everything a detector finds that
//! is not a stable landmark: reflections, lights, rain drops.

use glam::DVec3;
use semloc::geometry::{Camera, Pose};
use semloc::rng::SplitMix64;

use super::conditions::Condition;
use super::descriptors::{self, DescriptorModel};
use super::scene::Scene;
use super::world::{Landmark, LandmarkGrid, SET_STATIC, class, mix};

pub use super::descriptors::DESCRIPTOR_DIM;

/// Landmarks closer than this are not detected (too large, out of focus), metres.
pub const MIN_RANGE: f64 = 2.5;

/// Where a keypoint comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Source {
    /// A landmark (index into `World::landmarks`).
    Landmark(u32),
    /// A clutter feature with its own appearance key.
    Clutter(u64),
}

/// One detected keypoint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Keypoint {
    /// Pixel position (COLMAP convention), as stored in the files.
    pub xy: [f32; 2],
    /// SIFT scale in pixels.
    pub scale: f32,
    /// Orientation in radians.
    pub orientation: f32,
    /// Landmark or clutter.
    pub source: Source,
}

impl Keypoint {
    /// COLMAP's 6-column keypoint: `x y a11 a12 a21 a22` with `A = scale * Rot(orientation)`.
    pub fn affine(&self) -> [f32; 6] {
        let (s, c) = self.orientation.sin_cos();
        [self.xy[0], self.xy[1], self.scale * c, -self.scale * s, self.scale * s, self.scale * c]
    }
}

/// The appearance key of landmark `l` under `cond` (vegetation changes appearance in
/// winter).
pub fn appearance_key(l: &Landmark, cond: &Condition) -> u64 {
    if cond.vegetation_changed && l.class == class::VEGETATION { mix(l.key, 0x5EA5) } else { l.key }
}

/// The descriptor of keypoint number `index` of an image whose noise stream is
/// `image_stream`: the base descriptor of its appearance plus condition noise, both drawn
/// from `model`.
pub fn observed_descriptor(
    model: DescriptorModel,
    landmarks: &[Landmark],
    cond: &Condition,
    image_stream: u64,
    index: usize,
    kp: &Keypoint,
    out: &mut [u8],
) {
    let key = match kp.source {
        Source::Landmark(i) => landmarks.get(i as usize).map_or(0, |l| appearance_key(l, cond)),
        Source::Clutter(k) => k,
    };
    let base = descriptors::base_descriptor(model, key);
    let mut rng = SplitMix64::for_stream(image_stream, index as u64);
    descriptors::add_noise(model, &base, cond.descriptor_noise as f32, &mut rng, out);
}

/// A camera to observe with.
pub struct View<'a> {
    /// Intrinsics.
    pub camera: &'a Camera,
    /// World-to-camera pose.
    pub pose: Pose,
    /// Landmark set of this capture's dynamic objects.
    pub set: u8,
    /// Condition.
    pub cond: &'a Condition,
    /// Random stream of this image.
    pub stream: u64,
    /// Largest keypoint noise radius in pixels (database: 0.5).
    pub max_keypoint_noise: f64,
}

/// Detects the keypoints of one image, ordered as a detector scans them (by row, then
/// column): landmarks first decided in increasing index order, then clutter.
pub fn observe(landmarks: &[Landmark], grid: &LandmarkGrid, scene: &Scene, view: &View<'_>) -> Vec<Keypoint> {
    let cam = view.camera;
    let center = view.pose.center();
    let cond = view.cond;
    let focal = cam.mean_focal();
    let (w, h) = (f64::from(cam.width), f64::from(cam.height));
    let max_range = 50.0 * cond.range_factor;
    let mut candidates: Vec<u32> = Vec::new();
    let forward = view.pose.viewing_direction();
    grid.for_each_near(center.truncate(), max_range, |i| candidates.push(i));
    candidates.sort_unstable();
    let mut kps = Vec::new();
    for &i in &candidates {
        let l = &landmarks[i as usize];
        if l.set != SET_STATIC && l.set != view.set {
            continue;
        }
        let v = l.pos - center;
        let dist = v.length();
        if dist < MIN_RANGE || dist > f64::from(l.range) * cond.range_factor || v.dot(forward) <= 0.0 {
            continue;
        }
        if -v.dot(l.normal) < 0.2 * dist {
            continue;
        }
        let p_cam = view.pose.transform(l.pos);
        let Some(px) = cam.project(p_cam) else { continue };
        if px.x < 1.0 || px.y < 1.0 || px.x > w - 1.0 || px.y > h - 1.0 {
            continue;
        }
        let mut rng = SplitMix64::for_stream(view.stream, u64::from(i));
        let mut p_detect = cond.detect_prob;
        if l.class == class::VEGETATION {
            p_detect *= cond.vegetation_detect;
        }
        if l.class == class::TERRAIN {
            p_detect *= cond.terrain_detect;
        }
        if l.class == class::ROAD || l.class == class::SIDEWALK {
            p_detect *= cond.ground_detect;
        }
        if !l.lit {
            p_detect *= cond.unlit_detect;
        }
        if rng.next_f64() >= p_detect {
            continue;
        }
        let dir = v / dist;
        let tol = 0.03 + 0.002 * dist;
        if scene.first_hit(center, dir, dist - tol).is_some() {
            continue;
        }
        // Keypoint noise, limited to a radius (detectors localise to sub-pixel precision).
        let sigma = view.max_keypoint_noise.min(cond.keypoint_noise);
        let mut n = DVec3::new(rng.normal() * sigma, rng.normal() * sigma, 0.0);
        let limit = view.max_keypoint_noise.min(3.0 * sigma);
        if n.length() > limit {
            n *= limit / n.length();
        }
        let (x, y) = (px.x + n.x, px.y + n.y);
        // A detector never reports a keypoint outside its image.
        if x < 0.5 || y < 0.5 || x > w - 0.5 || y > h - 0.5 {
            continue;
        }
        let xy = [x as f32, y as f32];
        let orientation = (SplitMix64::new(mix(l.key, 0x0A)).next_f64() * std::f64::consts::TAU) as f32;
        let scale = (focal * 0.012 * f64::from(l.range) / dist).clamp(1.6, 16.0) as f32;
        kps.push(Keypoint { xy, scale, orientation, source: Source::Landmark(i) });
    }
    let mut rng = SplitMix64::for_stream(view.stream, u64::MAX);
    for k in 0..cond.clutter_features {
        let xy = [(1.0 + rng.next_f64() * (w - 2.0)) as f32, (1.0 + rng.next_f64() * (h - 2.0)) as f32];
        let scale = (1.6 + 6.0 * rng.next_f64() * rng.next_f64()) as f32;
        let orientation = (rng.next_f64() * std::f64::consts::TAU) as f32;
        kps.push(Keypoint { xy, scale, orientation, source: Source::Clutter(mix(view.stream, u64::from(k) + 1)) });
    }
    kps.sort_by(|a, b| a.xy[1].total_cmp(&b.xy[1]).then(a.xy[0].total_cmp(&b.xy[0])));
    kps
}
