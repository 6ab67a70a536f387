//! Rigid camera poses.
//!
//! Convention everywhere in semloc: a [`Pose`] maps **world to camera** (COLMAP's
//! `cam_from_world`): `x_cam = R * X_world + t`. The camera centre in the world is
//! `C = -R^T * t`. Quaternions are Hamilton, stored and printed w first
//! (`[qw, qx, qy, qz]`), as in COLMAP's `images.txt` and the visuallocalization.net
//! submission format. Units are the map's (metres for metric maps).

use glam::{DMat3, DQuat, DVec3};

/// A world-to-camera rigid transform: `x_cam = rotation * X_world + translation`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Rotation world -> camera (unit quaternion).
    pub rotation: DQuat,
    /// Translation world -> camera, in map units.
    pub translation: DVec3,
}

impl Default for Pose {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Pose {
    /// The identity pose: camera at the world origin looking down +Z.
    pub const IDENTITY: Pose = Pose { rotation: DQuat::IDENTITY, translation: DVec3::ZERO };

    /// Builds a pose from a rotation and a translation (world -> camera).
    pub fn new(rotation: DQuat, translation: DVec3) -> Self {
        Self { rotation, translation }
    }

    /// From COLMAP's `qw qx qy qz tx ty tz` (world -> camera). The quaternion is
    /// normalised; a zero or non-finite quaternion gives `None`.
    pub fn from_wxyz_t(q: [f64; 4], t: [f64; 3]) -> Option<Self> {
        let quat = DQuat::from_xyzw(q[1], q[2], q[3], q[0]);
        let norm = quat.length();
        if !norm.is_finite() || norm < 1e-12 || !t.iter().all(|v| v.is_finite()) {
            return None;
        }
        Some(Self { rotation: quat / norm, translation: DVec3::from_array(t) })
    }

    /// From a rotation matrix (world -> camera) and a translation.
    pub fn from_rotation_matrix(r: DMat3, t: DVec3) -> Self {
        Self { rotation: DQuat::from_mat3(&r).normalize(), translation: t }
    }

    /// From a camera centre in the world and a rotation world -> camera.
    pub fn from_center(rotation: DQuat, center: DVec3) -> Self {
        Self { rotation, translation: -(rotation * center) }
    }

    /// The quaternion as `[qw, qx, qy, qz]` with `qw >= 0` (a canonical sign, so
    /// printed poses compare textually).
    pub fn quat_wxyz(&self) -> [f64; 4] {
        let q = self.rotation;
        let s = if q.w < 0.0 { -1.0 } else { 1.0 };
        [s * q.w, s * q.x, s * q.y, s * q.z]
    }

    /// `[qw, qx, qy, qz, tx, ty, tz]`, the submission format's seven numbers.
    pub fn to_wxyz_t(&self) -> [f64; 7] {
        let q = self.quat_wxyz();
        let t = self.translation;
        [q[0], q[1], q[2], q[3], t.x, t.y, t.z]
    }

    /// Rotation matrix world -> camera.
    pub fn rotation_matrix(&self) -> DMat3 {
        DMat3::from_quat(self.rotation)
    }

    /// Maps a world point into the camera frame: `R * X + t`.
    #[inline]
    pub fn transform(&self, world: DVec3) -> DVec3 {
        self.rotation * world + self.translation
    }

    /// The camera centre in world coordinates: `-R^T * t`.
    pub fn center(&self) -> DVec3 {
        -(self.rotation.conjugate() * self.translation)
    }

    /// The optical axis (camera +Z) in world coordinates.
    pub fn viewing_direction(&self) -> DVec3 {
        self.rotation.conjugate() * DVec3::Z
    }

    /// The inverse transform (camera -> world), returned as a `Pose` whose
    /// `transform` maps camera points into the world.
    pub fn inverse(&self) -> Pose {
        let inv = self.rotation.conjugate();
        Pose { rotation: inv, translation: -(inv * self.translation) }
    }

    /// Composition `self ∘ other`: first `other`, then `self`.
    pub fn compose(&self, other: &Pose) -> Pose {
        Pose {
            rotation: (self.rotation * other.rotation).normalize(),
            translation: self.rotation * other.translation + self.translation,
        }
    }

    /// True when every component is finite.
    pub fn is_finite(&self) -> bool {
        self.rotation.is_finite() && self.translation.is_finite()
    }

    /// Distance between the camera centres of two poses, in map units
    /// (the benchmark's position error).
    pub fn position_error(&self, other: &Pose) -> f64 {
        (self.center() - other.center()).length()
    }

    /// Angle of the relative rotation `R_self * R_other^T`, in degrees
    /// (the benchmark's orientation error).
    pub fn rotation_error_deg(&self, other: &Pose) -> f64 {
        let rel = self.rotation * other.rotation.conjugate();
        // 2 * atan2(|v|, |w|) is accurate near zero, unlike acos.
        let v = DVec3::new(rel.x, rel.y, rel.z).length();
        (2.0 * v.atan2(rel.w.abs())).to_degrees()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn center_and_transform_agree() {
        let pose = Pose::new(DQuat::from_euler(glam::EulerRot::XYZ, 0.1, -0.4, 0.7), DVec3::new(1.0, 2.0, 3.0));
        let c = pose.center();
        assert!(pose.transform(c).length() < 1e-12);
        let back = pose.inverse().transform(pose.transform(DVec3::new(4.0, 5.0, 6.0)));
        assert!((back - DVec3::new(4.0, 5.0, 6.0)).length() < 1e-12);
    }

    #[test]
    fn wxyz_round_trip_and_errors() {
        let pose = Pose::from_wxyz_t([0.9938911371810438, 0.0372211, -0.020382, 0.10188], [0.73, 0.48, 63.7]).unwrap();
        let v = pose.to_wxyz_t();
        let again = Pose::from_wxyz_t([v[0], v[1], v[2], v[3]], [v[4], v[5], v[6]]).unwrap();
        assert!(pose.rotation_error_deg(&again) < 1e-9);
        assert!(pose.position_error(&again) < 1e-9);
        assert!(Pose::from_wxyz_t([0.0; 4], [0.0; 3]).is_none());
        assert!(Pose::from_wxyz_t([1.0, 0.0, 0.0, 0.0], [f64::NAN, 0.0, 0.0]).is_none());
    }

    #[test]
    fn rotation_error_of_known_angle() {
        let a = Pose::IDENTITY;
        let b = Pose::new(DQuat::from_rotation_y(3.0f64.to_radians()), DVec3::ZERO);
        assert!((a.rotation_error_deg(&b) - 3.0).abs() < 1e-9);
    }
}
