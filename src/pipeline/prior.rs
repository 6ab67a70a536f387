//! Position priors (a GNSS fix, or the last pose carried forward by odometry): they
//! restrict retrieval to the database images around them, and a final pose that
//! disagrees with them is not reported as a success.
//!
//! A prior is a Gaussian on the camera centre (world frame). Retrieval keeps the images
//! whose camera centre `c` passes `(c - p)^T (S + m^2 I)^-1 (c - p) <= k^2`, with `S` the
//! prior's covariance, `k` [`PriorOptions::gate_sigmas`] and `m`
//! [`PriorOptions::retrieval_margin`] (a query sees places some way from where the
//! database cameras stood); a final camera centre `C` agrees with the prior when
//! `(C - p)^T (S + m_c^2 I)^-1 (C - p) <= k^2`, `m_c` [`PriorOptions::check_margin`].

use glam::{DMat3, DQuat, DVec3};

use crate::map::Map;
pub use crate::pipeline::config::PriorOptions;
use crate::pipeline::result::MAX_REPORTED_CANDIDATES;
pub use crate::pipeline::result::PriorOutcome;
use crate::retrieval::{self, Candidate};

/// What is known of the camera's pose before the frame is looked at.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Prior {
    /// Expected camera centre, world frame, map units.
    pub position: DVec3,
    /// Covariance of `position`, world frame, map units squared.
    pub covariance: DMat3,
    /// Expected orientation (world-to-camera rotation) and its standard deviation
    /// (radians), when known (odometry chained onto the last pose); `None` for a
    /// position-only fix.
    pub rotation: Option<(DQuat, f64)>,
}

impl Prior {
    /// A position prior with standard deviation `sigma_h` in the ground plane and
    /// `sigma_v` along `up` (unit, world frame; the map's `MapMeta::up`), map units.
    pub fn position(position: DVec3, sigma_h: f64, sigma_v: f64, up: DVec3) -> Self {
        let up = up.normalize_or(DVec3::Z);
        let vertical = DMat3::from_cols(up * up.x, up * up.y, up * up.z);
        let covariance = (DMat3::IDENTITY - vertical) * (sigma_h * sigma_h) + vertical * (sigma_v * sigma_v);
        Self { position, covariance, rotation: None }
    }

    /// A position prior with a full covariance (world frame, map units squared).
    pub fn with_covariance(position: DVec3, covariance: DMat3) -> Self {
        Self { position, covariance, rotation: None }
    }

    /// This prior with an orientation prior (world-to-camera rotation, standard deviation
    /// in radians).
    pub fn with_rotation(self, rotation: DQuat, sigma_rad: f64) -> Self {
        Self { rotation: Some((rotation, sigma_rad)), ..self }
    }

    /// Whether every value is finite and the covariance is symmetric positive definite.
    pub fn is_valid(&self) -> bool {
        let c = self.covariance;
        let symmetric = (c - c.transpose()).to_cols_array().iter().all(|v| v.abs() <= 1e-9 * (1.0 + c.x_axis.x.abs()));
        // Sylvester's criterion: the leading principal minors are positive.
        let m1 = c.x_axis.x;
        let m2 = c.x_axis.x * c.y_axis.y - c.y_axis.x * c.x_axis.y;
        let positive = m1 > 0.0 && m2 > 0.0 && c.determinant() > 0.0;
        let rotation_ok =
            self.rotation.is_none_or(|(q, s)| q.is_finite() && q.length() > 1e-12 && s >= 0.0 && s.is_finite());
        self.position.is_finite()
            && c.to_cols_array().iter().all(|v| v.is_finite())
            && symmetric
            && positive
            && rotation_ok
    }

    /// The squared Mahalanobis distance of `point` under the covariance inflated by
    /// `margin^2` in every direction.
    pub fn distance2(&self, point: DVec3, margin: f64) -> f64 {
        let inflated = self.covariance + DMat3::from_diagonal(DVec3::splat(margin * margin));
        let d = point - self.position;
        d.dot(inflated.inverse() * d)
    }

    /// How far a pose's camera centre `centre` (world frame, map units) is from the prior,
    /// in standard deviations of the covariance widened by `options.check_margin`: the
    /// distance the final check compares with `options.gate_sigmas`.
    pub fn check_distance(&self, centre: DVec3, options: &PriorOptions) -> f64 {
        self.distance2(centre, options.check_margin).max(0.0).sqrt()
    }
}

/// A database image and its squared gate distance, for the candidates of a prior.
#[derive(Clone, Copy, Debug)]
struct Gated {
    candidate: Candidate,
    key: f32,
}

/// The top `k` database images inside the prior's retrieval gate into `out`: by
/// global-descriptor similarity with `global_query` (the projected, normalised query
/// descriptor) when the map has global descriptors, else nearest first. Ties by the
/// lower image index. Returns how many images the gate held. Visits only the grid cells
/// the gate overlaps when the map has an IMAGE_INDEX, every image otherwise.
pub(super) fn gated_candidates<D: AsRef<[u8]>>(
    map: &Map<D>,
    prior: &Prior,
    options: &PriorOptions,
    global_query: Option<&[f32]>,
    k: usize,
    out: &mut heapless::Vec<Candidate, MAX_REPORTED_CANDIDATES>,
) -> u32 {
    out.clear();
    let mut best: heapless::Vec<Gated, MAX_REPORTED_CANDIDATES> = heapless::Vec::new();
    let k = k.min(MAX_REPORTED_CANDIDATES);
    let origin = map.meta().origin();
    let gate2 = options.gate_sigmas * options.gate_sigmas;
    let database = map.global_descriptors().zip(global_query);
    let dim = global_query.map_or(0, <[f32]>::len);
    let heading = prior.rotation.map(|(q, sigma)| {
        let axis = q.inverse() * DVec3::Z;
        (axis, (options.heading_margin + options.gate_sigmas * sigma).min(std::f64::consts::PI).cos())
    });
    let mut inside = 0u32;
    let mut consider = |image: usize| {
        let Some(pose) = map.images().get(image).and_then(|r| r.pose()) else { return };
        let centre = pose.center() + origin;
        let d2 = prior.distance2(centre, options.retrieval_margin);
        if !(d2 <= gate2) {
            return;
        }
        if let Some((axis, min_cos)) = heading
            && pose.viewing_direction().dot(axis) < min_cos
        {
            return;
        }
        inside += 1;
        let (score, key) = match database {
            Some((rows, query)) => {
                let row = rows.get(image * dim..(image + 1) * dim).unwrap_or(&[]);
                let score = if row.len() == dim { retrieval::dot(query, row) } else { f32::NEG_INFINITY };
                (score, -score)
            }
            None => (f32::NAN, d2 as f32),
        };
        insert(&mut best, k, Gated { candidate: Candidate { image: image as u32, score }, key });
    };
    match map.image_index() {
        Some(index) => {
            for cell in gate_cells(map, prior, options) {
                index.cell_images(cell).iter().for_each(|i| consider(i.get() as usize));
            }
        }
        None => (0..map.images().len()).for_each(&mut consider),
    }
    for g in &best {
        let _ = out.push(g.candidate);
    }
    inside
}

/// Keeps `best` the `k` smallest keys (ties by image), sorted.
fn insert(best: &mut heapless::Vec<Gated, MAX_REPORTED_CANDIDATES>, k: usize, g: Gated) {
    // NaN keys (a non-finite descriptor row) compare false and go last.
    let before = |a: &Gated, b: &Gated| (a.key, a.candidate.image) < (b.key, b.candidate.image);
    if best.len() == k {
        match best.last() {
            Some(worst) if before(&g, worst) => {
                best.pop();
            }
            _ => return,
        }
    }
    let at = best.iter().position(|b| before(&g, b)).unwrap_or(best.len());
    let _ = best.insert(at, g);
}

/// The grid cells (indices) the prior's retrieval gate overlaps: the ellipsoid's extent
/// along each grid axis is `k sqrt(a^T S a)` for unit axis `a`.
fn gate_cells<D: AsRef<[u8]>>(map: &Map<D>, prior: &Prior, options: &PriorOptions) -> impl Iterator<Item = usize> {
    let meta = map.meta();
    let (nu, nv) = (meta.grid_nu.get() as i64, meta.grid_nv.get() as i64);
    let size = f64::from(meta.grid_cell_size.get());
    let [axis_u, axis_v] = meta.grid_axes().map(|a| a.as_dvec3());
    let local = prior.position - meta.origin();
    let inflated = prior.covariance + DMat3::from_diagonal(DVec3::splat(options.retrieval_margin.powi(2)));
    let range = |a: DVec3, origin: f32, n: i64| -> (i64, i64) {
        let centre = (local.dot(a) - f64::from(origin)) / size;
        let half = options.gate_sigmas * a.dot(inflated * a).max(0.0).sqrt() / size;
        let clamp = |x: f64| if x.is_finite() { (x.floor() as i64).clamp(0, (n - 1).max(0)) } else { 0 };
        (clamp(centre - half), clamp(centre + half))
    };
    let valid = nu > 0 && nv > 0 && size > 0.0 && size.is_finite();
    let (u0, u1) = if valid { range(axis_u, meta.grid_origin_uv[0].get(), nu) } else { (0, -1) };
    let (v0, v1) = if valid { range(axis_v, meta.grid_origin_uv[1].get(), nv) } else { (0, -1) };
    (v0..=v1).flat_map(move |iv| (u0..=u1).map(move |iu| (iv * nu + iu) as usize))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_horizontal_and_vertical_prior_has_that_covariance() {
        let p = Prior::position(DVec3::ZERO, 5.0, 2.0, DVec3::Z);
        assert!((p.covariance - DMat3::from_diagonal(DVec3::new(25.0, 25.0, 4.0))).abs_diff_eq(DMat3::ZERO, 1e-12));
        assert!(p.is_valid());
        assert!((p.distance2(DVec3::new(10.0, 0.0, 0.0), 0.0) - 4.0).abs() < 1e-12);
        // The margin widens the gate in every direction.
        assert!(p.distance2(DVec3::new(10.0, 0.0, 0.0), 5.0) < 4.0);
        let bad = Prior::with_covariance(DVec3::ZERO, DMat3::from_diagonal(DVec3::new(1.0, -1.0, 1.0)));
        assert!(!bad.is_valid());
        assert!(!Prior::position(DVec3::NAN, 1.0, 1.0, DVec3::Z).is_valid());
    }
}
