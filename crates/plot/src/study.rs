//! The study's figures: trajectory fans, time series, parameter distributions, the risk
//! field as a heat map, and grouped bars.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::clip::clip;
use crate::PlotError;

const CENTRE: RGBColor = RGBColor(30, 90, 200);
const EDGE: RGBColor = RGBColor(120, 120, 120);
const OBSTACLE: RGBColor = RGBColor(220, 20, 20);
const TRUTH: RGBColor = RGBColor(200, 0, 0);
const MEDIAN: RGBColor = RGBColor(0, 0, 0);
const SAMPLE: RGBColor = RGBColor(70, 130, 180);
const BASELINE: RGBColor = RGBColor(230, 140, 0);

/// Dispatches on the file extension to a PNG or SVG drawing area.
macro_rules! render {
    ($path:expr, $size:expr, $draw:ident, $($arg:expr),*) => {{
        let path: &Path = $path;
        let name = path.display().to_string();
        let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
        let drawn = match ext.as_deref() {
            Some("png") => $draw(BitMapBackend::new(path, $size).into_drawing_area(), $($arg),*),
            Some("svg") => $draw(SVGBackend::new(path, $size).into_drawing_area(), $($arg),*),
            _ => return Err(PlotError::Format { path: name }),
        };
        drawn.map_err(|message| PlotError::Draw { path: name, message })
    }};
}

fn err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// Bounds of points, padded, and widened so that a metre spans as many pixels on both axes
/// of a `w` x `h` plot when `equal` is set.
pub fn bounds(
    points: impl Iterator<Item = [f64; 2]>,
    pad: f64,
    equal: Option<(f64, f64)>,
) -> ((f64, f64), (f64, f64)) {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for [x, y] in points {
        if x.is_finite() && y.is_finite() {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    }
    if x0 > x1 {
        return ((0.0, 1.0), (0.0, 1.0));
    }
    let (mut dx, mut dy) = (
        (x1 - x0).max(1e-9) + 2.0 * pad,
        (y1 - y0).max(1e-9) + 2.0 * pad,
    );
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    if let Some((w, h)) = equal {
        if dx / w > dy / h {
            dy = dx * h / w;
        } else {
            dx = dy * w / h;
        }
    }
    (
        (cx - dx / 2.0, cx + dx / 2.0),
        (cy - dy / 2.0, cy + dy / 2.0),
    )
}

/// A fan of sampled trajectories seen from above.
#[derive(Debug, Clone, Default)]
pub struct FanPlot {
    /// Title.
    pub title: String,
    /// Centre line.
    pub centerline: Vec<[f64; 2]>,
    /// Lane edges.
    pub lane_edges: Vec<Vec<[f64; 2]>>,
    /// Obstacles.
    pub obstacles: Vec<[f64; 2]>,
    /// Obstacle diameter (m).
    pub obstacle_diameter: f64,
    /// Sampled trajectories.
    pub samples: Vec<Vec<[f64; 2]>>,
    /// Their median, if any.
    pub median: Vec<[f64; 2]>,
    /// The ground truth, if any.
    pub truth: Vec<[f64; 2]>,
    /// A baseline prediction, if any.
    pub baseline: Vec<[f64; 2]>,
    /// Equal scales on x and y (the default; the paper's figure does not have them).
    pub equal_axes: bool,
}

/// Draws a fan (`.png` or `.svg`).
pub fn fan_plot(p: &FanPlot, path: &Path, size: (u32, u32)) -> Result<(), PlotError> {
    if p.samples.is_empty() && p.truth.is_empty() {
        return Err(PlotError::Input(
            "a fan needs trajectories or a ground truth".into(),
        ));
    }
    render!(path, size, draw_fan, p)
}

fn draw_fan<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, p: &FanPlot) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(err)?;
    let (w, h) = root.dim_in_pixel();
    let px = (
        (w.saturating_sub(110)).max(1) as f64,
        (h.saturating_sub(110)).max(1) as f64,
    );
    let pts = p
        .samples
        .iter()
        .flatten()
        .chain(&p.truth)
        .chain(&p.median)
        .copied();
    let ((x0, x1), (y0, y1)) = bounds(pts, 3.0, p.equal_axes.then_some(px));
    let mut chart = ChartBuilder::on(&root)
        .caption(&p.title, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(err)?;
    let win = (x0, x1, y0, y1);
    for e in &p.lane_edges {
        for run in clip(e, win) {
            chart.draw_series(LineSeries::new(run, EDGE)).map_err(err)?;
        }
    }
    for (k, run) in clip(&p.centerline, win).into_iter().enumerate() {
        let a = chart
            .draw_series(DashedLineSeries::new(run, 6, 4, CENTRE.stroke_width(1)))
            .map_err(err)?;
        if k == 0 {
            a.label("centre line")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], CENTRE));
        }
    }
    for (i, s) in p.samples.iter().enumerate() {
        let a = chart
            .draw_series(LineSeries::new(
                s.iter().map(|q| (q[0], q[1])),
                SAMPLE.mix(0.25),
            ))
            .map_err(err)?;
        if i == 0 {
            a.label(format!("{} samples", p.samples.len()))
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], SAMPLE));
        }
    }
    for (k, run) in clip(&p.baseline, win).into_iter().enumerate() {
        let a = chart
            .draw_series(LineSeries::new(run, BASELINE.stroke_width(2)))
            .map_err(err)?;
        if k == 0 {
            a.label("baseline (constant speed and turn rate)")
                .legend(|(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], BASELINE.stroke_width(2))
                });
        }
    }
    if !p.median.is_empty() {
        chart
            .draw_series(LineSeries::new(
                p.median.iter().map(|q| (q[0], q[1])),
                MEDIAN.stroke_width(2),
            ))
            .map_err(err)?
            .label("median of samples")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], MEDIAN.stroke_width(2)));
    }
    if !p.truth.is_empty() {
        let step = (p.truth.len() / 60).max(1);
        chart
            .draw_series(
                p.truth
                    .iter()
                    .step_by(step)
                    .map(|q| Cross::new((q[0], q[1]), 3, TRUTH)),
            )
            .map_err(err)?
            .label("ground truth")
            .legend(|(x, y)| Cross::new((x + 10, y), 3, TRUTH));
    }
    let metres_per_px = (x1 - x0) / px.0;
    let r = ((p.obstacle_diameter / 2.0 / metres_per_px).round() as i32).max(3);
    chart
        .draw_series(
            p.obstacles
                .iter()
                .filter(|q| q[0] >= x0 && q[0] <= x1 && q[1] >= y0 && q[1] <= y1)
                .map(|q| Circle::new((q[0], q[1]), r, OBSTACLE.filled())),
        )
        .map_err(err)?;
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(err)?;
    root.present().map_err(err)?;
    Ok(())
}

/// One series of a line plot.
#[derive(Debug, Clone, Default)]
pub struct Series {
    /// Legend label; empty = none.
    pub label: String,
    /// Points `(x, y)`.
    pub points: Vec<(f64, f64)>,
    /// Colour index into plotters' `Palette99`; `None` = the sample blue, faint.
    pub color: Option<usize>,
    /// Stroke width.
    pub width: u32,
    /// Draw markers instead of a line.
    pub markers: bool,
}

/// Line plots in one or more panels side by side.
#[derive(Debug, Clone, Default)]
pub struct LinePlot {
    /// Title of the figure.
    pub title: String,
    /// Panels: title, x label, y label, series.
    pub panels: Vec<(String, String, String, Vec<Series>)>,
}

/// Draws line plots (`.png` or `.svg`).
pub fn line_plot(p: &LinePlot, path: &Path, size: (u32, u32)) -> Result<(), PlotError> {
    if p.panels.is_empty() {
        return Err(PlotError::Input(
            "a line plot needs at least one panel".into(),
        ));
    }
    render!(path, size, draw_lines, p)
}

fn color_of(s: &Series) -> RGBAColor {
    match s.color {
        Some(c) if c == usize::MAX => TRUTH.to_rgba(),
        Some(c) => Palette99::pick(c).to_rgba(),
        None => SAMPLE.mix(0.25),
    }
}

fn draw_lines<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, p: &LinePlot) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(err)?;
    let root = root.titled(&p.title, ("sans-serif", 22)).map_err(err)?;
    let areas = root.split_evenly((1, p.panels.len()));
    for (area, (title, xl, yl, series)) in areas.iter().zip(&p.panels) {
        let pts = series
            .iter()
            .flat_map(|s| s.points.iter().map(|q| [q.0, q.1]));
        let ((x0, x1), (y0, y1)) = bounds(pts, 0.0, None);
        let pad = 0.05 * (y1 - y0).max(1e-6);
        let mut chart = ChartBuilder::on(area)
            .caption(title, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc(xl.as_str())
            .y_desc(yl.as_str())
            .draw()
            .map_err(err)?;
        let mut labelled = false;
        for s in series {
            let c = color_of(s);
            let style = ShapeStyle {
                color: c,
                filled: s.markers,
                stroke_width: s.width.max(1),
            };
            let anno = if s.markers {
                let step = (s.points.len() / 80).max(1);
                chart
                    .draw_series(
                        s.points
                            .iter()
                            .step_by(step)
                            .map(|&q| Cross::new(q, 3, style)),
                    )
                    .map_err(err)?
            } else {
                chart
                    .draw_series(LineSeries::new(s.points.iter().copied(), style))
                    .map_err(err)?
            };
            if !s.label.is_empty() {
                labelled = true;
                anno.label(s.label.clone())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
            }
        }
        if labelled {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .draw()
                .map_err(err)?;
        }
    }
    root.present().map_err(err)?;
    Ok(())
}

/// Histograms, one panel per named set of values (parameter distributions).
pub fn histograms(
    title: &str,
    panels: &[(String, Vec<f64>)],
    path: &Path,
    size: (u32, u32),
) -> Result<(), PlotError> {
    if panels.is_empty() {
        return Err(PlotError::Input(
            "histograms need at least one panel".into(),
        ));
    }
    render!(path, size, draw_hist, title, panels)
}

fn draw_hist<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    panels: &[(String, Vec<f64>)],
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(err)?;
    let root = root.titled(title, ("sans-serif", 22)).map_err(err)?;
    let areas = root.split_evenly((1, panels.len()));
    for (i, (area, (name, vals))) in areas.iter().zip(panels).enumerate() {
        let vals: Vec<f64> = vals.iter().copied().filter(|v| v.is_finite()).collect();
        let lo = vals.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = vals.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let (lo, hi) = if vals.is_empty() {
            (0.0, 1.0)
        } else if hi - lo < 1e-12 {
            (lo - 0.5, hi + 0.5)
        } else {
            (lo, hi)
        };
        let bins = 12usize;
        let width = (hi - lo) / bins as f64;
        let mut counts = vec![0usize; bins];
        for v in &vals {
            counts[(((v - lo) / width) as usize).min(bins - 1)] += 1;
        }
        let top = counts.iter().copied().max().unwrap_or(1).max(1) as f64 * 1.1;
        let mut chart = ChartBuilder::on(area)
            .caption(format!("{name} (n = {})", vals.len()), ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(40)
            .build_cartesian_2d(lo..hi, 0.0..top)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_labels(4)
            .y_desc("fits")
            .disable_x_mesh()
            .draw()
            .map_err(err)?;
        let c = Palette99::pick(i).mix(0.7);
        chart
            .draw_series(counts.iter().enumerate().map(|(k, &n)| {
                let a = lo + k as f64 * width;
                Rectangle::new([(a, 0.0), (a + width, n as f64)], c.filled())
            }))
            .map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(())
}

/// A scalar field on a regular grid with points over it.
#[derive(Debug, Clone, Default)]
pub struct HeatMap {
    /// Title.
    pub title: String,
    /// x range of the grid (m).
    pub x: (f64, f64),
    /// y range of the grid (m).
    pub y: (f64, f64),
    /// Cells along x.
    pub nx: usize,
    /// Cells along y.
    pub ny: usize,
    /// `nx * ny` values, row `j` (y) major: `values[j * nx + i]`.
    pub values: Vec<f64>,
    /// Points drawn over the field with a weight in [0, 1] (size and darkness).
    pub points: Vec<([f64; 2], f64)>,
    /// Centre line.
    pub centerline: Vec<[f64; 2]>,
    /// Obstacles.
    pub obstacles: Vec<[f64; 2]>,
    /// The state the field is seen from.
    pub marker: Option<[f64; 2]>,
    /// Label of the colour scale.
    pub scale_label: String,
}

/// Draws a heat map (`.png` or `.svg`) with equal scales on x and y.
pub fn heat_map(p: &HeatMap, path: &Path, size: (u32, u32)) -> Result<(), PlotError> {
    if p.values.len() != p.nx * p.ny || p.nx == 0 || p.ny == 0 {
        return Err(PlotError::Input(format!(
            "a heat map needs nx * ny = {} values, got {}",
            p.nx * p.ny,
            p.values.len()
        )));
    }
    render!(path, size, draw_heat, p)
}

fn heat_color(t: f64) -> RGBColor {
    // White (low) through yellow and orange to dark red (high).
    let t = t.clamp(0.0, 1.0);
    let stops = [
        (1.0, 1.0, 1.0),
        (1.0, 0.93, 0.5),
        (0.98, 0.55, 0.2),
        (0.55, 0.0, 0.05),
    ];
    let f = t * (stops.len() - 1) as f64;
    let k = (f.floor() as usize).min(stops.len() - 2);
    let w = f - k as f64;
    let (a, b) = (stops[k], stops[k + 1]);
    let m = |p: f64, q: f64| ((p + w * (q - p)) * 255.0).round() as u8;
    RGBColor(m(a.0, b.0), m(a.1, b.1), m(a.2, b.2))
}

fn draw_heat<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, p: &HeatMap) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(err)?;
    let (w, h) = root.dim_in_pixel();
    let (main, bar) = root.split_horizontally(w.saturating_sub(110));
    let px = (
        (w.saturating_sub(110 + 90)).max(1) as f64,
        (h.saturating_sub(100)).max(1) as f64,
    );
    let corners = [[p.x.0, p.y.0], [p.x.1, p.y.1]];
    let ((x0, x1), (y0, y1)) = bounds(corners.into_iter(), 0.0, Some(px));
    let mut chart = ChartBuilder::on(&main)
        .caption(&p.title, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .disable_mesh()
        .draw()
        .map_err(err)?;
    let lo = p
        .values
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .fold(f64::INFINITY, f64::min);
    let hi = p
        .values
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .fold(f64::NEG_INFINITY, f64::max);
    let span = (hi - lo).max(1e-12);
    let (dx, dy) = ((p.x.1 - p.x.0) / p.nx as f64, (p.y.1 - p.y.0) / p.ny as f64);
    chart
        .draw_series(
            (0..p.ny)
                .flat_map(|j| (0..p.nx).map(move |i| (i, j)))
                .map(|(i, j)| {
                    let v = p.values[j * p.nx + i];
                    let (a, b) = (p.x.0 + i as f64 * dx, p.y.0 + j as f64 * dy);
                    Rectangle::new(
                        [(a, b), (a + dx, b + dy)],
                        heat_color((v - lo) / span).filled(),
                    )
                }),
        )
        .map_err(err)?;
    let inside = |q: &&[f64; 2]| q[0] >= x0 && q[0] <= x1 && q[1] >= y0 && q[1] <= y1;
    for run in clip(&p.centerline, (x0, x1, y0, y1)) {
        chart
            .draw_series(DashedLineSeries::new(run, 8, 5, CENTRE.stroke_width(2)))
            .map_err(err)?;
    }
    chart
        .draw_series(p.points.iter().map(|(q, wgt)| {
            let r = (1.0 + 5.0 * wgt.clamp(0.0, 1.0).sqrt()).round() as i32;
            Circle::new(
                (q[0], q[1]),
                r,
                BLACK.mix(0.3 + 0.7 * wgt.clamp(0.0, 1.0)).filled(),
            )
        }))
        .map_err(err)?;
    chart
        .draw_series(
            p.obstacles
                .iter()
                .filter(inside)
                .map(|q| Circle::new((q[0], q[1]), 4, OBSTACLE.filled())),
        )
        .map_err(err)?;
    if let Some(m) = p.marker {
        chart
            .draw_series(std::iter::once(TriangleMarker::new(
                (m[0], m[1]),
                8,
                BLUE.filled(),
            )))
            .map_err(err)?;
    }
    // Colour scale.
    let mut sc = ChartBuilder::on(&bar)
        .margin_top(40)
        .margin_bottom(50)
        .margin_right(10)
        .y_label_area_size(55)
        .caption(&p.scale_label, ("sans-serif", 12))
        .build_cartesian_2d(0.0..1.0, lo..hi.max(lo + 1e-12))
        .map_err(err)?;
    sc.configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_labels(6)
        .draw()
        .map_err(err)?;
    let n = 100;
    sc.draw_series((0..n).map(|k| {
        let (a, b) = (
            lo + span * k as f64 / n as f64,
            lo + span * (k + 1) as f64 / n as f64,
        );
        Rectangle::new(
            [(0.0, a), (1.0, b)],
            heat_color(k as f64 / n as f64).filled(),
        )
    }))
    .map_err(err)?;
    root.present().map_err(err)?;
    Ok(())
}

/// Bars, one panel per measure, one bar per group in each.
pub fn bar_panels(
    title: &str,
    groups: &[String],
    panels: &[(String, Vec<f64>)],
    path: &Path,
    size: (u32, u32),
) -> Result<(), PlotError> {
    if panels.is_empty() || groups.is_empty() {
        return Err(PlotError::Input(
            "bars need at least one panel and one group".into(),
        ));
    }
    render!(path, size, draw_bars, title, groups, panels)
}

fn draw_bars<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    groups: &[String],
    panels: &[(String, Vec<f64>)],
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(err)?;
    let root = root.titled(title, ("sans-serif", 22)).map_err(err)?;
    let cols = panels.len().clamp(1, 2);
    let rows = panels.len().div_ceil(cols);
    let areas = root.split_evenly((rows, cols));
    for (area, (name, vals)) in areas.iter().zip(panels) {
        let finite: Vec<f64> = vals
            .iter()
            .map(|v| if v.is_finite() { *v } else { 0.0 })
            .collect();
        let lo = finite.iter().copied().fold(0.0f64, f64::min);
        let hi = finite.iter().copied().fold(0.0f64, f64::max).max(lo + 1e-9) * 1.15;
        let mut chart = ChartBuilder::on(area)
            .caption(name, ("sans-serif", 16))
            .margin(12)
            .x_label_area_size(35)
            .y_label_area_size(60)
            .build_cartesian_2d(
                (0..groups.len().saturating_sub(1).max(1)).into_segmented(),
                lo..hi,
            )
            .map_err(err)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_label_formatter(&|x| match x {
                SegmentValue::CenterOf(i) => groups.get(*i).cloned().unwrap_or_default(),
                _ => String::new(),
            })
            .draw()
            .map_err(err)?;
        chart
            .draw_series(finite.iter().enumerate().map(|(i, &v)| {
                Rectangle::new(
                    [
                        (SegmentValue::Exact(i), 0.0),
                        (SegmentValue::Exact(i + 1), v),
                    ],
                    Palette99::pick(i).mix(0.8).filled(),
                )
            }))
            .map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_figure_writes_png_and_svg() {
        let dir = tempfile::tempdir().unwrap();
        let line: Vec<[f64; 2]> = (0..50).map(|i| [i as f64, 0.0]).collect();
        let fan = FanPlot {
            title: "fan".into(),
            centerline: line.clone(),
            obstacles: vec![[25.0, 0.0]],
            obstacle_diameter: 0.3,
            samples: (0..5)
                .map(|k| line.iter().map(|p| [p[0], 0.1 * k as f64]).collect())
                .collect(),
            median: line.clone(),
            truth: line.clone(),
            baseline: line.clone(),
            equal_axes: true,
            ..FanPlot::default()
        };
        let lines = LinePlot {
            title: "speed".into(),
            panels: vec![(
                "a".into(),
                "t (s)".into(),
                "v (m/s)".into(),
                vec![Series {
                    label: "x".into(),
                    points: vec![(0.0, 1.0), (1.0, 2.0)],
                    color: Some(0),
                    width: 2,
                    markers: false,
                }],
            )],
        };
        let heat = HeatMap {
            title: "h".into(),
            x: (0.0, 10.0),
            y: (-2.0, 2.0),
            nx: 4,
            ny: 2,
            values: vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0],
            points: vec![([1.0, 0.0], 0.5)],
            scale_label: "risk".into(),
            ..HeatMap::default()
        };
        for ext in ["png", "svg"] {
            let f = |n: &str| dir.path().join(format!("{n}.{ext}"));
            fan_plot(&fan, &f("fan"), (600, 400)).unwrap();
            line_plot(&lines, &f("lines"), (600, 400)).unwrap();
            histograms(
                "params",
                &[("A".into(), vec![1.0, 2.0, 2.5]), ("B".into(), vec![0.0])],
                &f("hist"),
                (600, 300),
            )
            .unwrap();
            heat_map(&heat, &f("heat"), (600, 400)).unwrap();
            bar_panels(
                "bars",
                &["a".into(), "b".into()],
                &[("m".into(), vec![1.0, 2.0])],
                &f("bars"),
                (600, 400),
            )
            .unwrap();
            for n in ["fan", "lines", "hist", "heat", "bars"] {
                assert!(std::fs::metadata(f(n)).unwrap().len() > 500, "{n}.{ext}");
            }
        }
        assert!(heat_map(
            &HeatMap {
                nx: 3,
                ..heat.clone()
            },
            &dir.path().join("x.png"),
            (100, 100)
        )
        .is_err());
        assert!(fan_plot(&fan, &dir.path().join("x.gif"), (100, 100)).is_err());
    }

    #[test]
    fn clipping_cuts_at_the_window() {
        let runs = clip(
            &[[-10.0, 0.0], [10.0, 0.0], [10.0, 20.0]],
            (-5.0, 5.0, -5.0, 5.0),
        );
        assert_eq!(runs, vec![vec![(-5.0, 0.0), (5.0, 0.0)]]);
        assert!(clip(&[[100.0, 100.0], [101.0, 101.0]], (0.0, 1.0, 0.0, 1.0)).is_empty());
    }

    #[test]
    fn equal_bounds_keep_metres_square() {
        let ((x0, x1), (y0, y1)) = bounds(
            [[0.0, 0.0], [100.0, 1.0]].into_iter(),
            0.0,
            Some((400.0, 200.0)),
        );
        assert!(((x1 - x0) / 400.0 - (y1 - y0) / 200.0).abs() < 1e-9);
    }
}
