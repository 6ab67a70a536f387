//! Debug pictures of one localization: the query's label image with the map projected by
//! the final pose (agreeing points green, disagreeing red), and the candidates' semantic
//! scores as a bar chart.

use std::path::Path;

use anyhow::{Context, Result};
use image::{Rgb, RgbImage};
use semloc::map::Map;
use semloc::pipeline::{Localization, Status};
use semloc::semantics::classes::CLASS_COLORS;
use semloc::semantics::{LabelView, visit_visible_points};

use semloc::geometry::Pose;

use super::LoadedQuery;
use crate::model::LabelImage;

/// Writes `<dir>/<name>.labels.png` and `<dir>/<name>.scores.png` (`/` in names becomes
/// `_`); for a rejected query with a second mode, `<dir>/<name>.second_mode.labels.png` too
/// (the map projected by the distinct hypothesis that made the pose untrustworthy).
pub fn write_debug<D: AsRef<[u8]>>(dir: &Path, map: &Map<D>, query: &LoadedQuery, loc: &Localization) -> Result<()> {
    let stem = query.name.replace(['/', '\\'], "_");
    // A rejected pose is drawn too: the picture shows why it was not trusted.
    if let (Some(labels), Some(pose)) = (&query.labels, loc.pose.or(loc.estimate)) {
        let path = dir.join(format!("{stem}.labels.png"));
        projection(map, query, labels, &pose)?.save(&path).with_context(|| format!("writing {}", path.display()))?;
        if let (Status::Rejected(_), Some(second)) = (loc.status, loc.evidence.second_mode) {
            let path = dir.join(format!("{stem}.second_mode.labels.png"));
            projection(map, query, labels, &second.pose)?
                .save(&path)
                .with_context(|| format!("writing {}", path.display()))?;
        }
    }
    let best = loc.candidates.iter().map(|c| c.weight).fold(0.0f64, f64::max);
    let bars: Vec<(String, f64, bool)> = loc
        .candidates
        .iter()
        .map(|c| {
            let name = map.image_name(c.image as usize).unwrap_or("?").to_string();
            (name, c.semantic_score as f64, c.weight > 0.0 && c.weight == best)
        })
        .collect();
    if !bars.is_empty() {
        crate::plot::bar_chart_png(
            dir.join(format!("{stem}.scores.png")),
            &format!("{}: {} (orange: largest RANSAC weight)", query.name, verdict(loc)),
            &bars,
        )?;
    }
    Ok(())
}

/// The title of a query's debug pictures: its status (and whether the pose is the second
/// mode of a rejected one), confidence and, for a rejection, why.
pub fn verdict(loc: &Localization) -> String {
    let second = loc.evidence.second_mode.map_or(String::new(), |m| {
        format!(", second mode {:.0} m away explains {:.0} % as much", m.distance, 100.0 * m.inlier_ratio)
    });
    match loc.status {
        Status::Localized if loc.from_second_mode => {
            format!("localized from the second mode, confidence {:.2}{second}", loc.confidence)
        }
        Status::Localized => format!("localized, confidence {:.2}{second}", loc.confidence),
        Status::Rejected(reason) => format!("rejected ({}), confidence {:.2}{second}", reason.name(), loc.confidence),
        Status::NotLocalized => "not localized".to_string(),
    }
}

/// The query's label image (dimmed) with the map points that pass Eq. (1) at `pose`
/// (world-to-camera, world frame) projected: green where the labels agree, red where not.
fn projection<D: AsRef<[u8]>>(map: &Map<D>, query: &LoadedQuery, labels: &LabelImage, pose: &Pose) -> Result<RgbImage> {
    let (w, h) = (query.camera.width, query.camera.height);
    let mut img = RgbImage::new(w, h);
    let view = LabelView::new(labels.width, labels.height, &labels.data).context("label image size")?;
    for (x, y, px) in img.enumerate_pixels_mut() {
        let l = view.sample(x as f64 + 0.5, y as f64 + 0.5, w, h);
        let c = CLASS_COLORS.get(l as usize).copied().unwrap_or([0, 0, 0]);
        // Dim the labels so the projected points stand out.
        *px = Rgb([c[0] / 2 + 20, c[1] / 2 + 20, c[2] / 2 + 20]);
    }
    let origin = map.meta().origin();
    let pose_local = Pose::new(pose.rotation, pose.translation + pose.rotation * origin);
    let meta = map.meta();
    let radius = meta.max_d_max.get();
    visit_visible_points(
        meta,
        map.points(),
        map.grid_cells(),
        &pose_local,
        &query.camera,
        &view,
        radius,
        usize::MAX,
        |px, map_label, seen| {
            let colour = if map_label == seen { Rgb([40, 255, 40]) } else { Rgb([255, 40, 40]) };
            let (cx, cy) = (px.x as i64, px.y as i64);
            for dy in -2..=2i64 {
                for dx in -2..=2i64 {
                    let (x, y) = (cx + dx, cy + dy);
                    if x >= 0 && y >= 0 && x < w as i64 && y < h as i64 && dx * dx + dy * dy <= 5 {
                        img.put_pixel(x as u32, y as u32, colour);
                    }
                }
            }
        },
    );
    Ok(img)
}
