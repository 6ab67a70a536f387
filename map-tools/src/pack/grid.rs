//! The spatial index: a uniform grid on the ground plane whose cells hold contiguous
//! ranges of (re-ordered) map points, so the runtime enumerates the points near a pose in
//! time bounded by local density, not by map size.
//!
//! SfM frames are arbitrary, so the ground plane is estimated from the cameras: a car's
//! (or a walker's) camera is held roughly upright, so the mean of the cameras' "up"
//! directions (COLMAP's camera -Y axis in the world) is the plane normal.

use glam::DVec3;
use semloc::geometry::Pose;

/// Upper bound on the number of cells, so a hostile or degenerate extent cannot make the
/// index huge: the cell size grows until the grid fits.
pub const MAX_GRID_CELLS: usize = 1 << 22;

/// A ground-plane grid: orthonormal axes `u`, `v` spanning the plane, `up` its normal.
#[derive(Clone, Debug, PartialEq)]
pub struct GroundGrid {
    /// Unit normal of the ground plane (world frame).
    pub up: DVec3,
    /// First in-plane axis (unit).
    pub axis_u: DVec3,
    /// Second in-plane axis (unit), `up x axis_u`.
    pub axis_v: DVec3,
    /// Plane coordinates `(u, v)` of the grid's corner, in the frame the points were given in.
    pub origin_uv: [f64; 2],
    /// Cell edge length in map units.
    pub cell_size: f64,
    /// Cells along `u`.
    pub nu: u32,
    /// Cells along `v`.
    pub nv: u32,
}

/// The ground plane normal from camera poses: the mean camera "up" (`-Y` of the camera
/// frame) in the world. Falls back to world `-Y` (COLMAP's usual gravity-aligned first
/// camera) when the mean vanishes.
pub fn estimate_up(poses: &[Pose]) -> DVec3 {
    let sum: DVec3 = poses.iter().map(|p| p.rotation.conjugate() * DVec3::NEG_Y).sum();
    if sum.length() > 1e-9 { sum.normalize() } else { DVec3::NEG_Y }
}

impl GroundGrid {
    /// Fits a grid over `positions` (any frame) with the given normal.
    ///
    /// `target_points_per_cell` picks the cell size from the mean density over the occupied
    /// extent, clamped to `[min_cell, max_cell]`; the size then grows until the grid has
    /// at most [`MAX_GRID_CELLS`] cells.
    pub fn fit(up: DVec3, positions: &[DVec3], target_points_per_cell: f64, min_cell: f64, max_cell: f64) -> Self {
        let up = up.normalize();
        // In-plane axis: world X (or Z when X is nearly vertical) made orthogonal to up,
        // so the axes are deterministic and readable in pictures.
        let seed = if up.x.abs() < 0.9 { DVec3::X } else { DVec3::Z };
        let axis_u = (seed - up * seed.dot(up)).normalize();
        let axis_v = up.cross(axis_u);
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in positions {
            let uv = [p.dot(axis_u), p.dot(axis_v)];
            for k in 0..2 {
                lo[k] = lo[k].min(uv[k]);
                hi[k] = hi[k].max(uv[k]);
            }
        }
        if positions.is_empty() {
            (lo, hi) = ([0.0; 2], [0.0; 2]);
        }
        let area = ((hi[0] - lo[0]).max(1e-6)) * ((hi[1] - lo[1]).max(1e-6));
        let n = positions.len().max(1) as f64;
        let mut cell = (area * target_points_per_cell / n).sqrt().clamp(min_cell, max_cell);
        loop {
            let nu = ((hi[0] - lo[0]) / cell).floor() as u64 + 1;
            let nv = ((hi[1] - lo[1]) / cell).floor() as u64 + 1;
            if (nu * nv) as usize <= MAX_GRID_CELLS {
                return Self { up, axis_u, axis_v, origin_uv: lo, cell_size: cell, nu: nu as u32, nv: nv as u32 };
            }
            cell *= 1.5;
        }
    }

    /// Number of cells.
    pub fn num_cells(&self) -> usize {
        self.nu as usize * self.nv as usize
    }

    /// The cell index (`iv * nu + iu`) of a position, clamped into the grid.
    pub fn cell_of(&self, p: DVec3) -> usize {
        let iu = ((p.dot(self.axis_u) - self.origin_uv[0]) / self.cell_size).floor();
        let iv = ((p.dot(self.axis_v) - self.origin_uv[1]) / self.cell_size).floor();
        let iu = iu.clamp(0.0, (self.nu - 1) as f64) as usize;
        let iv = iv.clamp(0.0, (self.nv - 1) as f64) as usize;
        iv * self.nu as usize + iu
    }

    /// Orders points by cell: returns `(order, cell_starts)` where `order[new] = old` and
    /// cell `c` holds the new indices `cell_starts[c]..cell_starts[c + 1]`. Stable, so
    /// points keep their input order inside a cell (deterministic maps).
    pub fn sort_points(&self, positions: &[DVec3]) -> (Vec<u32>, Vec<u32>) {
        let cells: Vec<usize> = positions.iter().map(|p| self.cell_of(*p)).collect();
        let mut starts = vec![0u32; self.num_cells() + 1];
        for &c in &cells {
            starts[c + 1] += 1;
        }
        for c in 0..self.num_cells() {
            starts[c + 1] += starts[c];
        }
        let mut fill = starts.clone();
        let mut order = vec![0u32; positions.len()];
        for (old, &c) in cells.iter().enumerate() {
            order[fill[c] as usize] = old as u32;
            fill[c] += 1;
        }
        (order, starts)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DQuat;

    #[test]
    fn up_from_upright_cameras() {
        // Cameras looking along +Z with +Y down: up is -Y.
        let poses = [Pose::IDENTITY, Pose::new(DQuat::from_rotation_y(0.5), DVec3::ONE)];
        assert!((estimate_up(&poses) - DVec3::NEG_Y).length() < 1e-12);
    }

    #[test]
    fn grid_sorts_points_into_cells() {
        let pts: Vec<DVec3> = (0..100).map(|i| DVec3::new((i % 10) as f64, 0.0, (i / 10) as f64)).collect();
        let g = GroundGrid::fit(DVec3::NEG_Y, &pts, 4.0, 0.5, 100.0);
        let (order, starts) = g.sort_points(&pts);
        assert_eq!(*starts.last().unwrap() as usize, pts.len());
        let mut seen = order.clone();
        seen.sort();
        assert_eq!(seen, (0..100).collect::<Vec<u32>>());
        for c in 0..g.num_cells() {
            for new in starts[c]..starts[c + 1] {
                assert_eq!(g.cell_of(pts[order[new as usize] as usize]), c);
            }
        }
    }

    #[test]
    fn huge_extent_stays_bounded() {
        let pts = [DVec3::ZERO, DVec3::new(1e7, 0.0, 1e7)];
        let g = GroundGrid::fit(DVec3::NEG_Y, &pts, 1.0, 0.01, 0.02);
        assert!(g.num_cells() <= MAX_GRID_CELLS);
    }
}
