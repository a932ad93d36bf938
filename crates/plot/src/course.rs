//! The course map.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::clip::clip;
use crate::PlotError;

/// What a course map shows. Points are `[x, y]` in metres.
#[derive(Debug, Clone, Default)]
pub struct CourseMap {
    /// Title above the map.
    pub title: String,
    /// The centre line to keep, in driving order.
    pub centerline: Vec<[f64; 2]>,
    /// Lane edges and road borders, each a polyline.
    pub lane_edges: Vec<Vec<[f64; 2]>>,
    /// Obstacle centres, in driving order.
    pub obstacles: Vec<[f64; 2]>,
    /// Obstacle diameter, metres (drawn to scale in the close-ups).
    pub obstacle_diameter: f64,
    /// Half the width of each close-up window around an obstacle, metres; 0 = none.
    pub closeup_half_width: f64,
}

const CENTRE: RGBColor = RGBColor(30, 90, 200);
const EDGE: RGBColor = RGBColor(90, 90, 90);
const OBSTACLE: RGBColor = RGBColor(220, 20, 20);

/// Draws `map` to `path` (`.png` or `.svg`), `size` pixels wide and high.
pub fn course_map(map: &CourseMap, path: &Path, size: (u32, u32)) -> Result<(), PlotError> {
    if map.centerline.len() < 2 {
        return Err(PlotError::Input(
            "a course map needs a centre line of at least two points".into(),
        ));
    }
    let name = path.display().to_string();
    if size.0 < 64 || size.1 < 64 || size.0 > 8192 || size.1 > 8192 {
        return Err(PlotError::Input(format!(
            "{name}: an image of {} x {} pixels: each side must be from 64 to 8192 pixels",
            size.0, size.1
        )));
    }
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    if !matches!(ext.as_deref(), Some("png" | "svg")) {
        return Err(PlotError::Format { path: name });
    }
    // One clear line when the file cannot be written (plotters' own error is its Debug form).
    if let Err(e) = std::fs::File::create(path) {
        return Err(PlotError::Draw {
            path: name,
            message: format!("cannot write: {e}"),
        });
    }
    let drawn = match ext.as_deref() {
        Some("png") => draw(BitMapBackend::new(path, size).into_drawing_area(), map),
        Some("svg") => draw(SVGBackend::new(path, size).into_drawing_area(), map),
        _ => return Err(PlotError::Format { path: name }),
    };
    drawn.map_err(|message| {
        // No half-written image is left behind.
        let _ = std::fs::remove_file(path);
        PlotError::Draw {
            path: name,
            message,
        }
    })
}

/// Axis ranges around `points` padded by `pad`, widened so that one metre spans the same
/// number of pixels on both axes of a `w` x `h` pixel plot.
fn equal_ranges(
    points: impl Iterator<Item = [f64; 2]>,
    pad: f64,
    (w, h): (f64, f64),
) -> ((f64, f64), (f64, f64)) {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for [x, y] in points {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    let (mut dx, mut dy) = (x1 - x0 + 2.0 * pad, y1 - y0 + 2.0 * pad);
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    if dx / w > dy / h {
        dy = dx * h / w;
    } else {
        dx = dy * w / h;
    }
    (
        (cx - dx / 2.0, cx + dx / 2.0),
        (cy - dy / 2.0, cy + dy / 2.0),
    )
}

fn draw<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, map: &CourseMap) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(e)?;
    let closeups = map.closeup_half_width > 0.0 && !map.obstacles.is_empty();
    let (top, bottom) = if closeups {
        let (_, h) = root.dim_in_pixel();
        let (t, b) = root.split_vertically(h * 64 / 100);
        (t, Some(b))
    } else {
        (root.clone(), None)
    };

    // The whole course.
    let (label, mesh) = (50u32, 20u32);
    let (w, h) = top.dim_in_pixel();
    let plot_px = (
        (w.saturating_sub(label + mesh + 20)).max(1) as f64,
        (h.saturating_sub(label + mesh + 40)).max(1) as f64,
    );
    let all = map
        .centerline
        .iter()
        .chain(map.lane_edges.iter().flatten())
        .copied();
    let ((x0, x1), (y0, y1)) = equal_ranges(all, 50.0, plot_px);
    let mut chart = ChartBuilder::on(&top)
        .caption(&map.title, ("sans-serif", 22))
        .margin(10)
        .x_label_area_size(label)
        .y_label_area_size(label + mesh)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .light_line_style(WHITE)
        .draw()
        .map_err(e)?;
    for edge in &map.lane_edges {
        chart
            .draw_series(LineSeries::new(edge.iter().map(|p| (p[0], p[1])), EDGE))
            .map_err(e)?;
    }
    chart
        .draw_series(LineSeries::new(
            map.centerline.iter().map(|p| (p[0], p[1])),
            CENTRE.stroke_width(2),
        ))
        .map_err(e)?
        .label("centre line")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], CENTRE.stroke_width(2)));
    let start = map.centerline[0];
    chart
        .draw_series(std::iter::once(TriangleMarker::new(
            (start[0], start[1]),
            8,
            BLACK.filled(),
        )))
        .map_err(e)?
        .label("start")
        .legend(|(x, y)| TriangleMarker::new((x + 10, y), 6, BLACK.filled()));
    chart
        .draw_series(
            map.obstacles
                .iter()
                .map(|p| Circle::new((p[0], p[1]), 6, OBSTACLE.filled())),
        )
        .map_err(e)?
        .label("obstacle")
        .legend(|(x, y)| Circle::new((x + 10, y), 5, OBSTACLE.filled()));
    chart
        .draw_series(map.obstacles.iter().enumerate().map(|(i, p)| {
            Text::new(
                format!("{}", i + 1),
                (p[0], p[1]),
                ("sans-serif", 18).into_font().color(&OBSTACLE),
            )
        }))
        .map_err(e)?;
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .draw()
        .map_err(e)?;

    // One close-up per obstacle.
    if let Some(bottom) = bottom {
        let n = map.obstacles.len();
        let panels = bottom.split_evenly((1, n));
        let half = map.closeup_half_width;
        for (i, (panel, ob)) in panels.iter().zip(&map.obstacles).enumerate() {
            let (pw, ph) = panel.dim_in_pixel();
            let px = (
                pw.saturating_sub(60).max(1) as f64,
                ph.saturating_sub(70).max(1) as f64,
            );
            let corners = [[ob[0] - half, ob[1] - half], [ob[0] + half, ob[1] + half]];
            let ((x0, x1), (y0, y1)) = equal_ranges(corners.into_iter(), 0.0, px);
            let mut c = ChartBuilder::on(panel)
                .caption(format!("obstacle {}", i + 1), ("sans-serif", 16))
                .margin(8)
                .x_label_area_size(25)
                .y_label_area_size(35)
                .build_cartesian_2d(x0..x1, y0..y1)
                .map_err(e)?;
            c.configure_mesh()
                .disable_mesh()
                .x_labels(3)
                .y_labels(3)
                .label_style(("sans-serif", 11))
                .draw()
                .map_err(e)?;
            let window = (x0, x1, y0, y1);
            for edge in &map.lane_edges {
                for run in clip(edge, window) {
                    c.draw_series(LineSeries::new(run, EDGE)).map_err(e)?;
                }
            }
            for run in clip(&map.centerline, window) {
                c.draw_series(LineSeries::new(run, CENTRE)).map_err(e)?;
            }
            // To scale where that is visible, at least a few pixels otherwise.
            let metres_per_px = (x1 - x0) / px.0;
            let r = ((map.obstacle_diameter / 2.0 / metres_per_px).round() as i32).max(3);
            c.draw_series(std::iter::once(Circle::new(
                (ob[0], ob[1]),
                r,
                OBSTACLE.filled(),
            )))
            .map_err(e)?;
        }
    }
    root.present().map_err(e)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map() -> CourseMap {
        let centerline: Vec<[f64; 2]> = (0..=100).map(|i| [i as f64 * 10.0, 0.0]).collect();
        let edge = |y: f64| centerline.iter().map(|p| [p[0], y]).collect::<Vec<_>>();
        CourseMap {
            title: "test course".into(),
            lane_edges: vec![edge(-1.5), edge(1.5)],
            centerline,
            obstacles: vec![[300.0, 0.0], [700.0, 0.0]],
            obstacle_diameter: 0.3,
            closeup_half_width: 20.0,
        }
    }

    #[test]
    fn equal_ranges_keep_the_aspect() {
        let pts = [[0.0, 0.0], [100.0, 10.0]];
        let ((x0, x1), (y0, y1)) = equal_ranges(pts.into_iter(), 0.0, (200.0, 100.0));
        assert!(((x1 - x0) / 200.0 - (y1 - y0) / 100.0).abs() < 1e-12);
        assert!(x0 <= 0.0 && x1 >= 100.0 && y0 <= 0.0 && y1 >= 10.0);
    }

    #[test]
    fn clipping_cuts_at_the_window() {
        let line = [[-10.0, 0.0], [10.0, 0.0], [10.0, 20.0], [0.0, 1.0]];
        let runs = clip(&line, (-5.0, 5.0, -5.0, 5.0));
        assert_eq!(runs.len(), 2);
        assert_eq!(runs[0], vec![(-5.0, 0.0), (5.0, 0.0)]);
        let last = *runs[1].last().unwrap();
        assert!((last.0 - 0.0).abs() < 1e-12 && (last.1 - 1.0).abs() < 1e-12);
        assert!(clip(&line, (100.0, 101.0, 100.0, 101.0)).is_empty());
    }

    #[test]
    fn writes_png_and_svg() {
        let dir = tempfile::tempdir().unwrap();
        for name in ["m.png", "m.svg"] {
            let p = dir.path().join(name);
            course_map(&map(), &p, (800, 600)).unwrap();
            let bytes = std::fs::read(&p).unwrap();
            assert!(bytes.len() > 1000, "{name}: {} bytes", bytes.len());
        }
        let png = std::fs::read(dir.path().join("m.png")).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        let svg = std::fs::read_to_string(dir.path().join("m.svg")).unwrap();
        assert!(svg.contains("<svg") && svg.contains("obstacle 2"));
    }

    #[test]
    fn unknown_extension_is_an_error() {
        let e = course_map(&map(), Path::new("/tmp/x.bmpx"), (100, 100)).unwrap_err();
        assert!(e.to_string().contains("unknown image format"));
    }
}
