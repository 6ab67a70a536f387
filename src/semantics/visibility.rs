//! The paper's visibility test, Eq. (1): a map point `X` is projected into a query only
//! when the query camera sees it from a distance and a direction similar to those of the
//! database cameras that triangulated it:
//!
//! ```text
//! d_min < |v| < d_max  and  angle(v, v_m) < theta,   v = C_q - X
//! ```
//!
//! `d_min`/`d_max` are the smallest and largest distances from `X` to its observing
//! database camera centres, `theta` is the angle between the two most distant viewing
//! directions and `v_m` the unit vector midway between them.

use glam::{DVec3, Vec3};

/// Per-point statistics of Eq. (1), in map units and radians.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VisibilityStats {
    /// Smallest distance from the point to an observing camera centre.
    pub d_min: f64,
    /// Largest distance from the point to an observing camera centre.
    pub d_max: f64,
    /// Unit vector midway between the two extreme viewing directions (point -> camera).
    pub view_dir: DVec3,
    /// Angle between the two extreme viewing directions, at least the floor it was built with.
    pub theta: f64,
}

impl VisibilityStats {
    /// Computes the statistics of `point` from the centres of the cameras observing it.
    ///
    /// `theta_floor` (radians) keeps points seen from (almost) one direction testable:
    /// without it a point seen along one ray would never pass the angle test. Returns
    /// `None` when no centre is usable (empty, or every centre coincides with the point).
    ///
    /// Cost is quadratic in the track length (the extreme pair is found exhaustively);
    /// tracks longer than 64 are thinned to 64 evenly spaced views first.
    pub fn from_viewpoints(point: DVec3, centres: &[DVec3], theta_floor: f64) -> Option<Self> {
        const MAX_VIEWS: usize = 64;
        let stride = centres.len().div_ceil(MAX_VIEWS).max(1);
        let mut dirs: [DVec3; MAX_VIEWS] = [DVec3::ZERO; MAX_VIEWS];
        let mut n = 0;
        let (mut d_min, mut d_max) = (f64::INFINITY, 0.0f64);
        for (i, c) in centres.iter().enumerate() {
            let v = *c - point;
            let d = v.length();
            if !(d > 0.0) || !d.is_finite() {
                continue;
            }
            d_min = d_min.min(d);
            d_max = d_max.max(d);
            if i % stride == 0 && n < MAX_VIEWS {
                dirs[n] = v / d;
                n += 1;
            }
        }
        if n == 0 {
            return None;
        }
        // The extreme pair: smallest cosine. Ties go to the first pair found, so the
        // result does not depend on anything but the input order.
        let (mut best_cos, mut a, mut b) = (2.0f64, 0usize, 0usize);
        for i in 0..n {
            for j in i..n {
                let c = dirs[i].dot(dirs[j]);
                if c < best_cos {
                    (best_cos, a, b) = (c, i, j);
                }
            }
        }
        let theta = best_cos.clamp(-1.0, 1.0).acos();
        let mid = dirs[a] + dirs[b];
        // Opposite extreme directions have no midpoint: fall back to the mean direction.
        let view_dir = if mid.length() > 1e-9 {
            mid.normalize()
        } else {
            let mean: DVec3 = dirs[..n].iter().copied().sum();
            if mean.length() > 1e-9 { mean.normalize() } else { dirs[0] }
        };
        Some(Self { d_min, d_max, view_dir, theta: theta.max(theta_floor) })
    }
}

/// Eq. (1) on single-precision map values: is the point at `point` with the given
/// statistics visible from a camera centred at `camera_center` (same frame)?
///
/// `theta` is the point's angle in radians (for `theta >= pi` every direction passes); its
/// cosine is taken only for points within the distance bounds, which most points of a
/// scoring walk are not. Bounds are strict, as in the paper.
#[inline]
pub fn passes_eq1(point: Vec3, view_dir: Vec3, d_min: f32, d_max: f32, theta: f32, camera_center: Vec3) -> bool {
    let v = camera_center - point;
    let d2 = v.length_squared();
    if !(d2 > d_min * d_min && d2 < d_max * d_max) {
        return false;
    }
    // angle(v, v_m) < theta  <=>  v.v_m > |v| cos(theta)  (v_m is unit)
    v.dot(view_dir) > d2.sqrt() * theta.cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stats_of_two_views() {
        let x = DVec3::ZERO;
        let c = [DVec3::new(10.0, 0.0, 0.0), DVec3::new(0.0, 20.0, 0.0)];
        let s = VisibilityStats::from_viewpoints(x, &c, 0.0).unwrap();
        assert!((s.d_min - 10.0).abs() < 1e-12 && (s.d_max - 20.0).abs() < 1e-12);
        assert!((s.theta - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!((s.view_dir - DVec3::new(1.0, 1.0, 0.0).normalize()).length() < 1e-12);
    }

    #[test]
    fn floor_applies_to_single_direction() {
        let c = [DVec3::new(5.0, 0.0, 0.0), DVec3::new(8.0, 0.0, 0.0)];
        let s = VisibilityStats::from_viewpoints(DVec3::ZERO, &c, 0.2).unwrap();
        assert_eq!(s.theta, 0.2);
        assert!(VisibilityStats::from_viewpoints(DVec3::ZERO, &[DVec3::ZERO], 0.1).is_none());
    }

    #[test]
    fn eq1_accepts_similar_views_only() {
        let (p, dir) = (Vec3::ZERO, Vec3::X);
        let theta = 0.3f32;
        assert!(passes_eq1(p, dir, 5.0, 20.0, theta, Vec3::new(10.0, 1.0, 0.0)));
        assert!(!passes_eq1(p, dir, 5.0, 20.0, theta, Vec3::new(2.0, 0.0, 0.0)), "too close");
        assert!(!passes_eq1(p, dir, 5.0, 20.0, theta, Vec3::new(30.0, 0.0, 0.0)), "too far");
        assert!(!passes_eq1(p, dir, 5.0, 20.0, theta, Vec3::new(0.0, 10.0, 0.0)), "wrong side");
    }
}
