//! The semantic consistency score of a pose (the paper, section 3.2): the map points near
//! the pose that pass Eq. (1) are projected into the query's label image, and the score
//! is the number whose label agrees with the pixel they land on.

use glam::{DVec2, DVec3, Mat3};
use zerocopy::little_endian::U32;

use crate::geometry::{Camera, Pose};
use crate::map::layout::{MapMeta, PointRecord};
use crate::semantics::classes::IGNORE_LABEL;

/// A borrowed label image: one Cityscapes trainId per pixel, row-major, 255 = ignore.
/// It may have another size than the camera image: it is sampled by scaled coordinates
/// (nearest), as segmentation networks often run at a lower resolution.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LabelView<'a> {
    width: u32,
    height: u32,
    data: &'a [u8],
}

impl<'a> LabelView<'a> {
    /// A view of `data` as a `width x height` label image; `None` when the length does not
    /// match or the size is zero.
    pub fn new(width: u32, height: u32, data: &'a [u8]) -> Option<Self> {
        let n = (width as usize).checked_mul(height as usize)?;
        (n == data.len() && n > 0).then_some(Self { width, height, data })
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The label at pixel `(x, y)` of an image of `image_width x image_height` pixels
    /// (COLMAP convention), 255 outside.
    #[inline]
    pub fn sample(&self, x: f64, y: f64, image_width: u32, image_height: u32) -> u8 {
        // The pixel is the floor of these; for values in `[0, size)` (the only ones kept; NaN
        // fails the test) the floor is the truncation of `as`, which, unlike `f64::floor`,
        // needs no libm call on x86-64 without SSE4.1.
        let lx = x * self.width as f64 / image_width as f64;
        let ly = y * self.height as f64 / image_height as f64;
        if !(lx >= 0.0 && ly >= 0.0 && lx < self.width as f64 && ly < self.height as f64) {
            return IGNORE_LABEL;
        }
        self.data.get(ly as usize * self.width as usize + lx as usize).copied().unwrap_or(IGNORE_LABEL)
    }
}

/// The outcome of scoring one pose.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SemanticScore {
    /// Points whose label agrees with the label image: the paper's score.
    pub consistent: u32,
    /// Points that passed Eq. (1), projected into the image and met a usable label.
    pub projected: u32,
    /// Points tested against Eq. (1).
    pub tested: u32,
    /// The budget of tested points was reached before every nearby cell was visited.
    pub truncated: bool,
}

/// Scores `pose_local` (world-to-camera in the map's local frame) against `labels`: see
/// [`visit_visible_points`] for which points count. Allocation-free.
#[allow(clippy::too_many_arguments)]
pub fn score_pose(
    meta: &MapMeta,
    points: &[PointRecord],
    cells: &[U32],
    pose_local: &Pose,
    camera: &Camera,
    labels: &LabelView<'_>,
    radius: f32,
    budget: usize,
) -> SemanticScore {
    let (mut projected, mut consistent) = (0u32, 0u32);
    let (tested, truncated) =
        visit_visible_points(meta, points, cells, pose_local, camera, labels, radius, budget, |_, map_label, seen| {
            projected += 1;
            consistent += (map_label == seen) as u32;
        });
    SemanticScore { consistent, projected, tested, truncated }
}

/// Calls `visit(pixel, map_label, query_label)` for every labelled map point near
/// `pose_local` that passes Eq. (1), projects into the image and lands on a usable
/// (non-ignore) query label.
///
/// Enumerates the grid cells within `radius` (map units, in the ground plane) of the
/// camera centre, rows nearest the camera first, testing at most `budget` points.
/// Cells wholly outside the view (behind the camera, or beyond its image's left or right
/// edge where the camera model bounds them exactly) are skipped unread: their points could
/// not be visited, and they count as tested, so the budget cuts the walk where a walk
/// through them would.
/// Returns `(points tested, whether the budget cut the walk short)`.
#[allow(clippy::too_many_arguments)]
pub fn visit_visible_points(
    meta: &MapMeta,
    points: &[PointRecord],
    cells: &[U32],
    pose_local: &Pose,
    camera: &Camera,
    labels: &LabelView<'_>,
    radius: f32,
    budget: usize,
    mut visit: impl FnMut(DVec2, u8, u8),
) -> (u32, bool) {
    let mut tested = 0u32;
    let centre64 = pose_local.center();
    if !centre64.is_finite() {
        return (0, false);
    }
    let centre = centre64.as_vec3();
    let (nu, nv) = (meta.grid_nu.get() as i64, meta.grid_nv.get() as i64);
    let cell = meta.grid_cell_size.get();
    if nu <= 0 || nv <= 0 || !(cell > 0.0) || !(radius > 0.0) {
        return (0, false);
    }
    let [axis_u, axis_v] = meta.grid_axes();
    let (u, v) = (centre.dot(axis_u) - meta.grid_origin_uv[0].get(), centre.dot(axis_v) - meta.grid_origin_uv[1].get());
    let clamp = |x: f32, n: i64| ((x / cell).floor() as i64).clamp(0, n - 1);
    let (u0, u1) = (clamp(u - radius, nu), clamp(u + radius, nu));
    let (v0, v1) = (clamp(v - radius, nv), clamp(v + radius, nv));
    let rotation = Mat3::from_quat(pose_local.rotation.as_quat());
    let translation = pose_local.translation.as_vec3();
    let (w, h) = (camera.width, camera.height);
    // Rows nearest the camera first, so a budget cut keeps the closest points.
    let row_of = |k: i64| -> i64 {
        let centre_row = clamp(v, nv);
        let offset = (k + 1) / 2;
        if k % 2 == 1 { centre_row - offset } else { centre_row + offset }
    };
    let out_of_view = OutOfView::new(meta, pose_local, centre64, camera);
    let rows = (v1 - v0 + 1) * 2 + 1;
    for k in 0..rows {
        let iv = row_of(k);
        if iv < v0 || iv > v1 {
            continue;
        }
        // The row's cells beyond each plane form a run at one end (the bound is monotone
        // along the row), so those outside the view are runs at the two ends and the
        // others one range.
        let (mut keep_first, mut keep_last) = (u0, u1);
        while keep_first <= keep_last && out_of_view.holds(keep_first, iv) {
            keep_first += 1;
        }
        while keep_last >= keep_first && out_of_view.holds(keep_last, iv) {
            keep_last -= 1;
        }
        let offset = |iu: i64| cells.get((iv * nu + iu) as usize).map(|c| c.get() as usize);
        let (Some(row_start), Some(start), Some(end), Some(row_end)) =
            (offset(u0), offset(keep_first), offset(keep_last + 1), offset(u1 + 1))
        else {
            continue;
        };
        // A culled cell's points would be tested and rejected one by one: count them as
        // tested, so that the budget cuts the walk where it would without the cull.
        let before = start.saturating_sub(row_start);
        if tested as usize + before > budget {
            return (cut_at(budget), true);
        }
        tested += before as u32;
        let Some(range) = points.get(start..end.max(start)) else { continue };
        for p in range {
            if tested as usize >= budget {
                return (tested, true);
            }
            tested += 1;
            let label = p.label;
            if label == IGNORE_LABEL {
                continue;
            }
            let x = p.position();
            let d_min = p.d_min.get();
            let d_max = p.d_max.get();
            if !crate::semantics::passes_eq1(x, p.view_dir(), d_min, d_max, p.theta.get(), centre) {
                continue;
            }
            let x_cam = rotation * x + translation;
            if !(x_cam.z > 0.0) {
                continue;
            }
            let Some(px) = camera.project(DVec3::new(x_cam.x as f64, x_cam.y as f64, x_cam.z as f64)) else { continue };
            if !(px.x >= 0.0 && px.y >= 0.0 && px.x < w as f64 && px.y < h as f64) {
                continue;
            }
            let seen = labels.sample(px.x, px.y, w, h);
            if seen == IGNORE_LABEL {
                continue;
            }
            visit(px, label, seen);
        }
        let after = row_end.saturating_sub(end.max(start));
        if tested as usize + after > budget {
            return (cut_at(budget), true);
        }
        tested += after as u32;
    }
    (tested, false)
}

/// The count of tested points when the budget cuts the walk: the budget itself (a budget
/// beyond `u32::MAX` points is never reached, as `POINTS` holds fewer).
fn cut_at(budget: usize) -> u32 {
    u32::try_from(budget).unwrap_or(u32::MAX)
}

/// Which grid cells lie wholly outside the camera's view: behind it, or beyond the left
/// or right edge of its image. Every point in them that passes Eq. (1) would fail the walk's
/// own tests (`x_cam.z > 0`, then the pixel inside the image), so none can be visited.
///
/// Each bound is a plane through the camera centre `C`: no point with `a . (X - C) < 0`
/// can be visited, for a unit normal `a` (local frame). Behind: `a` is the optical axis
/// (the rotation's third row). Left and right: the rotated `(1, 0, -x_lo)` and
/// `(-1, 0, x_hi)` of [`Camera::column_bounds`] (`x_cam.x < x_lo x_cam.z` lands left of
/// the image, `x_cam.x >= x_hi x_cam.z` right of it), only for cameras whose distortion
/// makes those bounds exact.
///
/// Eq. (1) keeps a point `X` only within `d_max <= max_d_max = D` of `C`. Write `a =
/// alpha * axis_u + beta * axis_v + gamma * n` with `n = axis_u x axis_v`; then
/// `a . (X - C) = alpha * du + beta * dv + gamma * n . (X - C)`, where `du`, `dv` are the
/// plane coordinates of `X - C`, and the last term is at most `|gamma| |n| D`. A cell is
/// culled when, for one of the planes, the largest `alpha * du + beta * dv` over its extent
/// (border cells extend to infinity outwards, as points outside the grid are clamped into
/// them) plus that term is still below `-margin`. The margin covers the rounding of the
/// single-precision positions, cell bounds and `x_cam`.
struct OutOfView {
    /// Per plane, `alpha`, `beta` and `|gamma| |n| D + margin`: what a point's height off
    /// the grid plane can add, plus the rounding margin. Empty when the grid's axes are
    /// degenerate (nothing is culled).
    planes: heapless::Vec<([f64; 2], f64), 3>,
    /// `u`, `v` of the camera centre, relative to the grid's corner.
    centre_uv: [f64; 2],
    cell: f64,
    cells: [i64; 2],
}

impl OutOfView {
    fn new(meta: &MapMeta, pose_local: &Pose, centre: DVec3, camera: &Camera) -> Self {
        let [axis_u, axis_v] = meta.grid_axes().map(|a| a.as_dvec3());
        let n = axis_u.cross(axis_v);
        let (uu, uv, vv) = (axis_u.dot(axis_u), axis_u.dot(axis_v), axis_v.dot(axis_v));
        let det = uu * vv - uv * uv;
        let cell = f64::from(meta.grid_cell_size.get());
        let d = f64::from(meta.max_d_max.get());
        let margin = 0.01 * cell + 1e-3 * d + 1e-3;
        let origin = [f64::from(meta.grid_origin_uv[0].get()), f64::from(meta.grid_origin_uv[1].get())];
        let mut planes = heapless::Vec::new();
        if det > 1e-3 && cell.is_finite() && d.is_finite() {
            // The planes' normals in the camera frame, then in the local frame.
            let mut normals: heapless::Vec<DVec3, 3> = heapless::Vec::new();
            let _ = normals.push(DVec3::Z);
            if let Some([x_lo, x_hi]) = camera.column_bounds() {
                let _ = normals.push(DVec3::new(1.0, 0.0, -x_lo));
                let _ = normals.push(DVec3::new(-1.0, 0.0, x_hi));
            }
            let to_local = pose_local.rotation.conjugate();
            for normal in normals {
                let a = (to_local * normal).normalize();
                if !a.is_finite() {
                    continue;
                }
                let (bu, bv) = (a.dot(axis_u), a.dot(axis_v));
                let gamma = a.dot(n) / n.length_squared().max(f64::MIN_POSITIVE);
                let coefficients = [(vv * bu - uv * bv) / det, (uu * bv - uv * bu) / det];
                let _ = planes.push((coefficients, gamma.abs() * n.length() * d + margin));
            }
        }
        Self {
            planes,
            centre_uv: [centre.dot(axis_u) - origin[0], centre.dot(axis_v) - origin[1]],
            cell,
            cells: [i64::from(meta.grid_nu.get()), i64::from(meta.grid_nv.get())],
        }
    }

    /// Cell `(iu, iv)` is wholly outside the view.
    fn holds(&self, iu: i64, iv: i64) -> bool {
        // The cell's extent along each axis, relative to the camera centre, unbounded
        // outwards at the border: the same for every plane.
        let extent = |index: i64, count: i64, centre: f64| {
            let low = if index == 0 { f64::NEG_INFINITY } else { index as f64 * self.cell };
            let high = if index == count - 1 { f64::INFINITY } else { (index + 1) as f64 * self.cell };
            [low - centre, high - centre]
        };
        let extents = [extent(iu, self.cells[0], self.centre_uv[0]), extent(iv, self.cells[1], self.centre_uv[1])];
        self.planes.iter().any(|(coefficients, slack)| {
            let mut largest = *slack;
            for (&coefficient, [low, high]) in coefficients.iter().zip(extents) {
                if coefficient != 0.0 {
                    largest += coefficient * if coefficient > 0.0 { high } else { low };
                }
            }
            largest < 0.0
        })
    }
}
