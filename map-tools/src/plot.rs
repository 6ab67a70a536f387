//! Small PNG plotting helpers on `plotters` (bitmap backend): cumulative curves and
//! horizontal bar charts, used by `eval`, `localize --debug-dir` and `synth`.
//!
//! Text is drawn with DejaVu Sans, embedded in the binary (`assets/DejaVuSans.ttf`, license
//! beside it), so plots look the same on every machine and need no system fonts.

use std::path::Path;
use std::sync::OnceLock;

use anyhow::{Result, anyhow};
use plotters::prelude::*;
use plotters::style::FontStyle;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// The embedded font (DejaVu Sans 2.37, Bitstream Vera license).
static FONT_BYTES: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// The family name the font is registered under (plotters' default family).
const FONT: &str = "sans-serif";

/// Tableau-10 colours: distinct, colour-blind tolerable, readable on white.
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// Colour of the `i`-th series (cycles through [`PALETTE`]).
fn series_color(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

/// Registers the embedded font with plotters once per process.
fn ensure_font() -> Result<()> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES).is_ok());
    if ok { Ok(()) } else { Err(anyhow!("the embedded plot font could not be loaded")) }
}

/// Turns a plotters error into one naming the output file.
fn plot_error(path: &Path) -> impl Fn(&dyn std::fmt::Display) -> anyhow::Error + '_ {
    move |e| anyhow!("cannot draw {}: {e}", path.display())
}

/// The x axis of a cumulative plot.
#[derive(Clone, Copy, Debug, PartialEq)]
enum XScale {
    /// `0..max`.
    Linear { max: f64 },
    /// `min..max` on a log10 axis (`0 < min < max`).
    Log { min: f64, max: f64 },
}

impl XScale {
    /// The plotted x range (log10 of the value range for a log axis).
    fn plot_range(self) -> (f64, f64) {
        match self {
            Self::Linear { max } => (0.0, max),
            Self::Log { min, max } => (min.log10(), max.log10()),
        }
    }

    /// A value's plotted x. Values left of the axis (and zero on a log axis) are moved onto
    /// its left edge so they count from there; values right of it stay there, uncounted.
    fn to_plot(self, value: f64) -> f64 {
        let (lo, _) = self.plot_range();
        let x = match self {
            Self::Linear { .. } => value,
            Self::Log { .. } => value.log10(),
        };
        x.max(lo)
    }

    /// The label of a plotted x.
    fn label(self, x: f64) -> String {
        let value = match self {
            Self::Linear { .. } => x,
            Self::Log { .. } => 10f64.powf(x),
        };
        format_number(value)
    }
}

/// A short readable number: integers without decimals, others with up to 3 significant
/// decimals and trailing zeros removed.
fn format_number(value: f64) -> String {
    if !value.is_finite() {
        return value.to_string();
    }
    let rounded = (value * 1e6).round() / 1e6;
    if rounded.fract() == 0.0 && rounded.abs() < 1e15 {
        return format!("{rounded:.0}");
    }
    let decimals = if rounded.abs() >= 100.0 {
        1
    } else if rounded.abs() >= 1.0 {
        2
    } else {
        3
    };
    let decimals = decimals.max((-rounded.abs().log10()).ceil() as usize).min(8);
    let text = format!("{rounded:.decimals$}");
    text.trim_end_matches('0').trim_end_matches('.').to_owned()
}

/// The staircase of an empirical cumulative distribution, as `(value, percent)` points:
/// the percentage of `values` that are `<= value`, over all values (NaN and infinite ones
/// count in the denominator but never in the numerator), between `x_lo` and `x_hi`.
pub fn cumulative_steps(values: &[f64], x_lo: f64, x_hi: f64) -> Vec<(f64, f64)> {
    let total = values.len();
    if total == 0 {
        return vec![(x_lo, 0.0), (x_hi, 0.0)];
    }
    let mut sorted: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    sorted.sort_by(f64::total_cmp);
    let percent = |count: usize| 100.0 * count as f64 / total as f64;
    let at_start = sorted.iter().take_while(|v| **v <= x_lo).count();
    let mut points = vec![(x_lo, percent(at_start))];
    let mut count = at_start;
    for &value in sorted.iter().skip(at_start).take_while(|v| **v <= x_hi) {
        points.push((value, percent(count)));
        count += 1;
        points.push((value, percent(count)));
    }
    points.push((x_hi, percent(count)));
    points
}

/// Draws cumulative distribution curves, one per series, on a linear x axis `0..x_max`:
/// y is the percentage of the series' values `<= x` (non-finite values, e.g. failed
/// queries, count as never reached), and the y axis is labelled "% of queries". The legend
/// shows each series' name. 1000 x 650 px.
pub fn cumulative_curves_png(
    path: impl AsRef<Path>,
    title: &str,
    x_label: &str,
    series: &[(String, Vec<f64>)],
    x_max: f64,
) -> Result<()> {
    if !(x_max > 0.0 && x_max.is_finite()) {
        return Err(anyhow!("cumulative plot: x_max must be positive and finite, got {x_max}"));
    }
    draw_cumulative(path.as_ref(), title, x_label, series, XScale::Linear { max: x_max })
}

/// Like [`cumulative_curves_png`] on a log10 x axis `x_min..x_max`; values below `x_min`
/// count from the left edge.
pub fn cumulative_curves_log_png(
    path: impl AsRef<Path>,
    title: &str,
    x_label: &str,
    series: &[(String, Vec<f64>)],
    x_min: f64,
    x_max: f64,
) -> Result<()> {
    if !(x_min > 0.0 && x_max > x_min && x_max.is_finite()) {
        return Err(anyhow!("cumulative log plot: need 0 < x_min < x_max, got {x_min}..{x_max}"));
    }
    draw_cumulative(path.as_ref(), title, x_label, series, XScale::Log { min: x_min, max: x_max })
}

fn draw_cumulative(
    path: &Path,
    title: &str,
    x_label: &str,
    series: &[(String, Vec<f64>)],
    scale: XScale,
) -> Result<()> {
    ensure_font()?;
    let err = plot_error(path);
    let root = BitMapBackend::new(path, (1000, 650)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (x_lo, x_hi) = scale.plot_range();
    let mut chart = ChartBuilder::on(&root)
        .caption(title, (FONT, 26))
        .margin(20)
        .x_label_area_size(55)
        .y_label_area_size(70)
        .build_cartesian_2d(x_lo..x_hi, 0.0..100.0)
        .map_err(|e| err(&e))?;
    let x_labels = match scale {
        // One label per decade.
        XScale::Log { .. } => ((x_hi - x_lo).ceil() as usize + 1).max(2),
        XScale::Linear { .. } => 11,
    };
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc("% of queries")
        .x_labels(x_labels)
        .y_labels(11)
        .x_label_formatter(&|x| scale.label(*x))
        .y_label_formatter(&|y| format!("{y:.0}"))
        .label_style((FONT, 17))
        .axis_desc_style((FONT, 19))
        .x_max_light_lines(1)
        .y_max_light_lines(1)
        .light_line_style(RGBColor(235, 235, 235))
        .bold_line_style(RGBColor(200, 200, 200))
        .draw()
        .map_err(|e| err(&e))?;
    for (i, (name, values)) in series.iter().enumerate() {
        let color = series_color(i);
        let plotted: Vec<f64> = values.iter().map(|v| if v.is_finite() { scale.to_plot(*v) } else { *v }).collect();
        let points = cumulative_steps(&plotted, x_lo, x_hi);
        chart
            .draw_series(LineSeries::new(points, color.stroke_width(2)))
            .map_err(|e| err(&e))?
            .label(name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(2)));
    }
    if !series.is_empty() {
        chart
            .configure_series_labels()
            // Cumulative curves rise to the right: the upper left is where they are not.
            .position(SeriesLabelPosition::UpperLeft)
            .margin(12)
            .label_font((FONT, 17))
            .background_style(WHITE.mix(0.9))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

/// Draws a horizontal bar chart: one bar per `(label, value, highlight)`, top to bottom in
/// the given order, the value printed at the end of the bar; highlighted bars are drawn in
/// orange, the others in blue. The image is 1000 px wide and grows with the bar count.
pub fn bar_chart_png(path: impl AsRef<Path>, title: &str, bars: &[(String, f64, bool)]) -> Result<()> {
    ensure_font()?;
    let path = path.as_ref();
    let err = plot_error(path);
    let n = bars.len().max(1);
    let height = u32::try_from(120 + 34 * n).unwrap_or(u32::MAX).min(8000);
    let root = BitMapBackend::new(path, (1000, height)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;

    let finite = bars.iter().map(|b| b.1).filter(|v| v.is_finite());
    let lo = finite.clone().fold(0.0f64, f64::min);
    let hi = finite.fold(0.0f64, f64::max);
    let (lo, hi) = if hi > lo { (lo, hi) } else { (0.0, 1.0) };
    // Room at the ends for the value labels.
    let pad = 0.15 * (hi - lo);
    let x_range = (if lo < 0.0 { lo - pad } else { 0.0 })..(if hi > 0.0 { hi + pad } else { 0.0 });

    let label_font = (FONT, 16).into_font();
    let widest_label = bars
        .iter()
        .filter_map(|b| root.estimate_text_size(&b.0, &TextStyle::from(label_font.clone())).ok())
        .map(|(w, _)| w)
        .max()
        .unwrap_or(0);
    let label_area = widest_label.saturating_add(20).clamp(40, 450);

    // A long title (a query's name, verdict and second mode) shrinks to fit the width.
    let fits = |size: u32| {
        let style = TextStyle::from((FONT, f64::from(size)).into_font());
        root.estimate_text_size(title, &style).is_ok_and(|(w, _)| w <= 970)
    };
    let caption_size = (12..=24).rev().find(|&size| fits(size)).unwrap_or(12);
    let rows = n as f64;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, (FONT, f64::from(caption_size)))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(label_area)
        .build_cartesian_2d(x_range, -0.5..rows - 0.5)
        .map_err(|e| err(&e))?;
    // Bar i sits at y = n - 1 - i, so the first bar is on top; a label is printed only at
    // integer positions (the bar centres).
    let label_at = |y: &f64| {
        let index = (rows - 1.0 - y).round();
        if (rows - 1.0 - y - index).abs() > 1e-6 || index < 0.0 {
            return String::new();
        }
        bars.get(index as usize).map(|b| b.0.clone()).unwrap_or_default()
    };
    chart
        .configure_mesh()
        .disable_y_mesh()
        .y_labels(n)
        .y_label_formatter(&label_at)
        .x_label_formatter(&|x| format_number(*x))
        .x_max_light_lines(1)
        .label_style(label_font.clone())
        .light_line_style(RGBColor(235, 235, 235))
        .bold_line_style(RGBColor(200, 200, 200))
        .draw()
        .map_err(|e| err(&e))?;

    let normal = series_color(0);
    let highlight = series_color(1);
    chart
        .draw_series(bars.iter().enumerate().filter(|(_, b)| b.1.is_finite()).map(|(i, (_, value, hl))| {
            let y = rows - 1.0 - i as f64;
            let color = if *hl { highlight } else { normal };
            Rectangle::new([(0.0, y - 0.35), (*value, y + 0.35)], color.filled())
        }))
        .map_err(|e| err(&e))?;
    let value_font = (FONT, 15).into_font();
    chart
        .draw_series(bars.iter().enumerate().map(|(i, (_, value, _))| {
            let y = rows - 1.0 - i as f64;
            let x = if value.is_finite() { *value } else { 0.0 };
            let anchor = if x < 0.0 { HPos::Right } else { HPos::Left };
            let style = value_font.clone().color(&BLACK).pos(Pos::new(anchor, VPos::Center));
            let gap = 0.01 * (hi - lo) * if x < 0.0 { -1.0 } else { 1.0 };
            Text::new(format!(" {} ", format_number(*value)), (x + gap, y), style)
        }))
        .map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steps_count_failures_in_the_denominator() {
        let points = cumulative_steps(&[0.5, f64::INFINITY, 0.1, 20.0], 0.0, 10.0);
        assert_eq!(points.first(), Some(&(0.0, 0.0)));
        assert_eq!(points.last(), Some(&(10.0, 50.0)));
        assert!(points.contains(&(0.1, 25.0)) && points.contains(&(0.5, 50.0)));
        assert!(points.windows(2).all(|w| w[0].0 <= w[1].0 && w[0].1 <= w[1].1));
        assert_eq!(cumulative_steps(&[0.0, 1.0], 0.0, 1.0), vec![(0.0, 50.0), (1.0, 50.0), (1.0, 100.0), (1.0, 100.0)]);
    }

    #[test]
    fn numbers_are_short() {
        assert_eq!(format_number(10.0), "10");
        assert_eq!(format_number(0.01), "0.01");
        assert_eq!(format_number(0.25), "0.25");
        assert_eq!(format_number(2.5), "2.5");
        assert_eq!(format_number(10f64.powf(-2.0)), "0.01");
        assert_eq!(format_number(0.001234), "0.001");
    }
}

/// One line of [`line_chart_png`].
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// Legend text.
    pub name: String,
    /// `(x, y)` points, drawn in order.
    pub points: Vec<(f64, f64)>,
    /// Palette index: series that belong together share a colour.
    pub color: usize,
    /// Dashed instead of solid.
    pub dashed: bool,
}

/// One chart of [`panels_png`]: line series on linear axes.
#[derive(Clone, Debug, PartialEq)]
pub struct Panel<'a> {
    /// The panel's caption.
    pub title: &'a str,
    /// Axis descriptions.
    pub x_label: &'a str,
    /// Axis descriptions.
    pub y_label: &'a str,
    /// Axis ranges.
    pub x_range: (f64, f64),
    /// Axis ranges.
    pub y_range: (f64, f64),
    /// The lines.
    pub series: &'a [Series],
    /// Draw `y = x` in grey (the ideal of a reliability diagram).
    pub diagonal: bool,
    /// Vertical grey lines at these x, each with its legend text (chosen thresholds).
    pub markers: &'a [(f64, &'a str)],
    /// Draw the legend (in the lower left corner).
    pub legend: bool,
}

/// Draws line series on linear axes `x_range` x `y_range`, with a legend; with `diagonal`,
/// the line `y = x` in grey (the ideal of a reliability diagram). Points are marked.
/// 1000 x 650 px.
#[allow(clippy::too_many_arguments)] // a chart's title, labels and ranges
pub fn line_chart_png(
    path: impl AsRef<Path>,
    title: &str,
    x_label: &str,
    y_label: &str,
    x_range: (f64, f64),
    y_range: (f64, f64),
    series: &[Series],
    diagonal: bool,
) -> Result<()> {
    let panel = Panel { title, x_label, y_label, x_range, y_range, series, diagonal, markers: &[], legend: true };
    panels_png(path, None, &[panel], (1000, 650))
}

/// Draws `panels` side by side, under an optional overall `title`, into a PNG of `size`
/// pixels.
pub fn panels_png(path: impl AsRef<Path>, title: Option<&str>, panels: &[Panel<'_>], size: (u32, u32)) -> Result<()> {
    ensure_font()?;
    let path = path.as_ref();
    let err = plot_error(path);
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let body = match title {
        Some(title) => root.titled(title, (FONT, 22)).map_err(|e| err(&e))?,
        None => root.clone(),
    };
    let areas = body.split_evenly((1, panels.len().max(1)));
    for (area, panel) in areas.iter().zip(panels) {
        draw_panel(area, panel).map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

fn draw_panel<'b>(
    area: &DrawingArea<BitMapBackend<'b>, plotters::coord::Shift>,
    panel: &Panel<'_>,
) -> std::result::Result<(), DrawingAreaErrorKind<<BitMapBackend<'b> as DrawingBackend>::ErrorType>> {
    let Panel { title, x_label, y_label, x_range, y_range, series, diagonal, markers, legend } = *panel;
    let mut chart = ChartBuilder::on(area)
        .caption(title, (FONT, 20))
        .margin(20)
        .x_label_area_size(55)
        .y_label_area_size(70)
        .build_cartesian_2d(x_range.0..x_range.1, y_range.0..y_range.1)?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .x_labels(11)
        .y_labels(11)
        .x_label_formatter(&|x| format_number(*x))
        .y_label_formatter(&|y| format_number(*y))
        .label_style((FONT, 17))
        .axis_desc_style((FONT, 19))
        .light_line_style(RGBColor(235, 235, 235))
        .bold_line_style(RGBColor(200, 200, 200))
        .draw()?;
    let grey = RGBColor(150, 150, 150);
    if diagonal {
        chart
            .draw_series(LineSeries::new([(x_range.0, y_range.0), (x_range.1, y_range.1)], grey.stroke_width(1)))?
            .label("ideal")
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], grey.stroke_width(1)));
    }
    for (i, &(x, text)) in markers.iter().enumerate() {
        // Darker for each further marker, so that two thresholds stay apart in the legend.
        let shade = 110u8.saturating_sub(50 * i as u8);
        let dark = RGBColor(shade, shade, shade);
        chart
            .draw_series(LineSeries::new([(x, y_range.0), (x, y_range.1)], dark.stroke_width(2)))?
            .label(text)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], dark.stroke_width(2)));
    }
    // Clipped to the y range, so a panel can zoom on small values.
    let clip = |p: &(f64, f64)| (p.0, p.1.clamp(y_range.0, y_range.1));
    for s in series {
        let color = series_color(s.color);
        let style = color.stroke_width(2);
        let points: Vec<(f64, f64)> = s.points.iter().map(clip).collect();
        if s.dashed {
            // Dashes: every other segment of the polyline, resampled at 1/60 of the x range.
            let step = (x_range.1 - x_range.0) / 60.0;
            let dense = resample(&points, step);
            let dashes = dense.windows(2).step_by(2).map(|w| PathElement::new(vec![w[0], w[1]], style));
            chart.draw_series(dashes)?;
        } else {
            chart.draw_series(LineSeries::new(points.iter().copied(), style))?;
        }
        chart
            .draw_series(points.iter().map(|p| Circle::new(*p, 2, color.filled())))?
            .label(s.name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], style));
    }
    if legend {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerLeft)
            .margin(12)
            .label_font((FONT, 15))
            .background_style(WHITE.mix(0.9))
            .border_style(BLACK)
            .draw()?;
    }
    Ok(())
}

/// The polyline through `points` with extra points every `step` along x.
fn resample(points: &[(f64, f64)], step: f64) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    for w in points.windows(2) {
        let (a, b) = (w[0], w[1]);
        let n = (((b.0 - a.0).abs() / step).ceil() as usize).clamp(1, 1000);
        for i in 0..n {
            let f = i as f64 / n as f64;
            out.push((a.0 + f * (b.0 - a.0), a.1 + f * (b.1 - a.1)));
        }
    }
    out.extend(points.last());
    out
}
