//! The top-down overview picture: ground classes (pale), building footprints and tree
//! crowns, the SfM points coloured by class (Cityscapes palette), the database
//! trajectory (black), the query trajectories (one colour per condition, night ones
//! dark) and the aliased modules (magenta frames).

use glam::DVec2;
use image::{Rgb, RgbImage};
use semloc::semantics::classes::CLASS_COLORS;

use super::scene::Shape;
use super::trajectory::CameraPlacement;
use super::world::{World, class};

/// Marker colours of the nine query conditions, in `CONDITIONS` order.
pub const CONDITION_COLORS: [[u8; 3]; 9] = [
    [255, 140, 0],   // dawn: orange
    [200, 60, 0],    // dusk: rust
    [0, 170, 0],     // OC-summer: green
    [0, 190, 230],   // OC-winter: cyan
    [90, 90, 255],   // rain: light blue
    [120, 220, 255], // snow: ice
    [255, 215, 0],   // sun: yellow
    [20, 0, 120],    // night: dark blue
    [110, 0, 110],   // night-rain: dark purple
];

/// Draws the overview; `points` are `(position, class)`, queries `(placement, condition)`.
pub fn draw_overview(
    world: &World,
    points: &[([f64; 3], u8)],
    db: &[CameraPlacement],
    queries: &[(CameraPlacement, usize)],
    max_side_px: u32,
) -> RgbImage {
    let (lo, hi) = world.extent();
    let size = hi - lo;
    let scale = (f64::from(max_side_px) / size.x.max(size.y)).min(6.0);
    let w = (size.x * scale).ceil() as u32;
    let h = (size.y * scale).ceil() as u32;
    let to_px = |p: DVec2| -> (i64, i64) { (((p.x - lo.x) * scale) as i64, ((hi.y - p.y) * scale) as i64) };
    let pale = |c: [u8; 3], keep: f64| Rgb([0, 1, 2].map(|k| (f64::from(c[k]) * keep + 255.0 * (1.0 - keep)) as u8));
    let mut img = RgbImage::new(w, h);
    for y in 0..h {
        for x in 0..w {
            let p = DVec2::new(lo.x + (f64::from(x) + 0.5) / scale, hi.y - (f64::from(y) + 0.5) / scale);
            let c = world.ground_class(p.x, p.y);
            img.put_pixel(x, y, pale(CLASS_COLORS[usize::from(c)], 0.35));
        }
    }
    let put = |img: &mut RgbImage, x: i64, y: i64, c: Rgb<u8>| {
        if x >= 0 && y >= 0 && x < i64::from(w) && y < i64::from(h) {
            img.put_pixel(x as u32, y as u32, c);
        }
    };
    for prim in &world.static_primitives {
        match prim.shape {
            Shape::Box { min, max } => {
                let (x0, y1) = to_px(min.truncate());
                let (x1, y0) = to_px(max.truncate());
                let col = pale(CLASS_COLORS[usize::from(prim.class)], 0.3);
                for y in y0..=y1 {
                    for x in x0..=x1 {
                        put(&mut img, x, y, col);
                    }
                }
            }
            Shape::Cylinder { center, radius, .. } if prim.class == class::VEGETATION && radius > 1.0 => {
                let (cx, cy) = to_px(center);
                let r = (radius * scale) as i64;
                let col = pale(CLASS_COLORS[usize::from(class::VEGETATION)], 0.5);
                for dy in -r..=r {
                    for dx in -r..=r {
                        if dx * dx + dy * dy <= r * r {
                            put(&mut img, cx + dx, cy + dy, col);
                        }
                    }
                }
            }
            _ => {}
        }
    }
    for (p, c) in points {
        let (x, y) = to_px(DVec2::new(p[0], p[1]));
        let col = Rgb(CLASS_COLORS[usize::from(*c)]);
        for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
            put(&mut img, x + dx, y + dy, col);
        }
    }
    for a in &world.aliases {
        let (cx, cy) = to_px(a.center);
        let r = (world.config.alias_size[0] * 0.5 * scale) as i64;
        for k in -r..=r {
            for t in [-r, r] {
                put(&mut img, cx + k, cy + t, Rgb([255, 0, 255]));
                put(&mut img, cx + t, cy + k, Rgb([255, 0, 255]));
            }
        }
    }
    for cam in db {
        let (x, y) = to_px(cam.center.truncate());
        put(&mut img, x, y, Rgb([0, 0, 0]));
        put(&mut img, x + 1, y, Rgb([0, 0, 0]));
        put(&mut img, x, y + 1, Rgb([0, 0, 0]));
        put(&mut img, x + 1, y + 1, Rgb([0, 0, 0]));
    }
    let marker = (scale * 0.8).clamp(1.0, 3.0) as i64;
    for (cam, cond) in queries {
        let col = Rgb(CONDITION_COLORS[(*cond).min(8)]);
        let (x, y) = to_px(cam.center.truncate());
        for dy in -marker..=marker {
            for dx in -marker..=marker {
                put(&mut img, x + dx, y + dy, col);
            }
        }
        // A heading tick.
        let d = DVec2::new(cam.yaw.cos(), cam.yaw.sin());
        for k in 0..(4 * marker) {
            let q = cam.center.truncate() + d * (k as f64 / scale);
            let (qx, qy) = to_px(q);
            put(&mut img, qx, qy, col);
        }
    }
    img
}
