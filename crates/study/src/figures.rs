//! The study's figures, drawn with `riskfield-plot` from the study's results. Every function
//! writes the PNG and the SVG of a figure: `<stem>.png` and `<stem>.svg`.

use std::path::Path;
use std::sync::Arc;

use riskfield_model::{Course, Model, RiskParams, State, Workspace};
use riskfield_plot::{
    bar_panels, fan_plot, heat_map, histograms, line_plot, FanPlot, HeatMap, LinePlot, Series,
};

use crate::characterize::Characterization;
use crate::protocol::TrialResult;
use crate::segments::SegmentFit;
use crate::{Result, StudyError};

fn both(
    stem: &Path,
    mut draw: impl FnMut(&Path) -> std::result::Result<(), riskfield_plot::PlotError>,
) -> Result<()> {
    if let Some(d) = stem.parent() {
        std::fs::create_dir_all(d).map_err(|e| StudyError::io(d, e))?;
    }
    for ext in ["png", "svg"] {
        let p = stem.with_extension(ext);
        draw(&p).map_err(|e| StudyError::Invalid(e.to_string()))?;
    }
    Ok(())
}

/// The lane edges: the centre line offset by half the lane width on each side.
pub fn lane_edges(course: &Course) -> Vec<Vec<[f64; 2]>> {
    let c = course.centerline();
    let h = 0.5 * course.lane_width();
    [h, -h]
        .iter()
        .map(|&off| {
            (0..c.len())
                .map(|i| {
                    let (a, b) = (c[i.saturating_sub(1)], c[(i + 1).min(c.len() - 1)]);
                    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
                    let l = dx.hypot(dy).max(1e-12);
                    [c[i][0] - off * dy / l, c[i][1] + off * dx / l]
                })
                .collect()
        })
        .collect()
}

/// The course map with close-ups of the obstacles.
pub fn course_map(course: &Course, title: &str, stem: &Path) -> Result<()> {
    let map = riskfield_plot::CourseMap {
        title: title.into(),
        centerline: course.centerline().to_vec(),
        lane_edges: lane_edges(course),
        obstacles: course.obstacles().to_vec(),
        obstacle_diameter: course.obstacle_diameter(),
        closeup_half_width: 15.0,
    };
    both(stem, |p| riskfield_plot::course_map(&map, p, (1400, 1000)))
}

/// The fan of one evaluated trial (x, y; equal scales unless `equal_axes` is false) and its
/// speed over time, each against the ground truth.
pub fn trial_figures(
    course: &Course,
    r: &TrialResult,
    horizon: f64,
    equal_axes: bool,
    fan_stem: &Path,
    speed_stem: &Path,
) -> Result<()> {
    let Some(f) = &r.fan else { return Ok(()) };
    let n = f.t.iter().take_while(|t| **t <= horizon + 1e-9).count();
    let xy = |v: &[[f64; 3]]| v.iter().take(n).map(|p| [p[0], p[1]]).collect::<Vec<_>>();
    let plot = FanPlot {
        title: format!(
            "{}: {} samples from t0 = {:.1} s, {horizon} s ahead",
            r.id,
            f.samples.len(),
            r.t0
        ),
        centerline: course.centerline().to_vec(),
        lane_edges: lane_edges(course),
        obstacles: course.obstacles().to_vec(),
        obstacle_diameter: course.obstacle_diameter(),
        samples: f.samples.iter().map(|s| xy(s)).collect(),
        median: xy(&f.median),
        truth: f
            .truth
            .iter()
            .filter(|q| q[0] <= horizon + 1e-9)
            .map(|q| [q[1], q[2]])
            .collect(),
        baseline: xy(&f.baseline),
        equal_axes,
    };
    both(fan_stem, |p| fan_plot(&plot, p, (1100, 800)))?;
    let mut series: Vec<Series> = f
        .samples
        .iter()
        .map(|s| Series {
            points: f.t.iter().zip(s).take(n).map(|(t, p)| (*t, p[2])).collect(),
            width: 1,
            ..Series::default()
        })
        .collect();
    series.push(Series {
        label: "median of samples".into(),
        points: f
            .t
            .iter()
            .zip(&f.median)
            .take(n)
            .map(|(t, p)| (*t, p[2]))
            .collect(),
        color: Some(1),
        width: 3,
        markers: false,
    });
    series.push(Series {
        label: "baseline".into(),
        points: f
            .t
            .iter()
            .zip(&f.baseline)
            .take(n)
            .map(|(t, p)| (*t, p[2]))
            .collect(),
        color: Some(3),
        width: 2,
        markers: false,
    });
    series.push(Series {
        label: "ground truth".into(),
        points: f
            .truth
            .iter()
            .filter(|q| q[0] <= horizon + 1e-9)
            .map(|q| (q[0], q[3]))
            .collect(),
        color: Some(usize::MAX),
        width: 1,
        markers: true,
    });
    let lp = LinePlot {
        title: format!("{}: speed", r.id),
        panels: vec![(
            "".into(),
            "time from t0 (s)".into(),
            "speed (m/s)".into(),
            series,
        )],
    };
    both(speed_stem, |p| line_plot(&lp, p, (1000, 600)))
}

/// Histograms of the fitted weights A..E over the segment fits (Table 1's data).
pub fn parameter_distributions(fits: &[SegmentFit], stem: &Path) -> Result<()> {
    let panels: Vec<(String, Vec<f64>)> = riskfield_model::PARAM_NAMES
        .iter()
        .enumerate()
        .map(|(k, n)| {
            (
                n.to_string(),
                fits.iter().filter_map(|f| f.weights[k]).collect(),
            )
        })
        .collect();
    both(stem, |p| {
        histograms(
            &format!(
                "fitted weights over {} obstacle segments (identified fits only)",
                fits.len()
            ),
            &panels,
            p,
            (1600, 400),
        )
    })
}

/// The risk field around an obstacle for a state and preview time: the background is
/// `ln(1 + risk)` of the risk `A dc^2 + B exp(-do^2 / d_o^2)` of a car at each position with the state's heading
/// (the terms of Eq. vehicle-model-risk that depend on position), the dots are the preview
/// positions of every grid control, darker and larger the more likely the control.
pub fn risk_heat_map(
    course: &Arc<Course>,
    params: RiskParams,
    preview: f64,
    state: State,
    obstacle: usize,
    stem: &Path,
) -> Result<()> {
    let model = Model::new(
        course.clone(),
        riskfield_model::ControlGrid::paper_default(),
        params,
        preview,
        riskfield_model::ObstacleTerm::Paper,
    )?;
    let o = course.obstacles()[obstacle];
    let (half_x, half_y) = (35.0, 12.0);
    let (x, y) = (
        (o[0] - half_x, o[0] + half_x),
        (o[1] - half_y, o[1] + half_y),
    );
    let (nx, ny) = (140usize, 48usize);
    let w = params.as_array();
    let field = model.field();
    let values: Vec<f64> = (0..ny)
        .flat_map(|j| (0..nx).map(move |i| (i, j)))
        .map(|(i, j)| {
            let px = x.0 + (i as f64 + 0.5) * (x.1 - x.0) / nx as f64;
            let py = y.0 + (j as f64 + 0.5) * (y.1 - y.0) / ny as f64;
            let s = State::new(px, py, state.v, state.psi);
            let dc = course.distance_to_centerline(px, py);
            let d2 = field.obstacle_distance2(&s, o);
            let dd = course.obstacle_diameter();
            (1.0 + w[0] * dc * dc + w[1] * (-d2 / (dd * dd)).exp()).ln()
        })
        .collect();
    let mut ws = Workspace::default();
    let probs = model.decide(&state, &mut ws).probs().to_vec();
    let pmax = probs.iter().copied().fold(0.0, f64::max).max(1e-300);
    let points = model
        .field()
        .grid()
        .controls()
        .iter()
        .zip(&probs)
        .map(|(u, p)| {
            let q = riskfield_model::propagate(&state, *u, preview);
            ([q.x, q.y], p / pmax)
        })
        .collect();
    let hm = HeatMap {
        title: format!("risk field near obstacle {}: state ({:.1}, {:.1}) at {:.1} m/s, preview {preview} s; dots: preview positions, darker = likelier", obstacle + 1, state.x, state.y, state.v),
        x,
        y,
        nx,
        ny,
        values,
        points,
        centerline: course.centerline().to_vec(),
        obstacles: course.obstacles().to_vec(),
        marker: Some([state.x, state.y]),
        scale_label: "ln(1 + A dc^2 + B kernel)".into(),
    };
    both(stem, |p| heat_map(&hm, p, (1400, 700)))
}

/// The characterisation figures: lateral offset along the course for A and B (low, median,
/// high), accelerations over time for D, the mean |turn rate| profile for E.
pub fn characterization_figures(
    course: &Course,
    ch: &Characterization,
    dt: f64,
    dir: &Path,
) -> Result<()> {
    let s_obs = course.obstacle_stations()[ch.obstacle];
    let cond = |n: &str| {
        ch.conditions
            .iter()
            .find(|c| c.name == n)
            .expect("condition")
    };
    let lateral = |w: &str| -> Vec<Series> {
        let mut out = Vec::new();
        for (i, name) in [
            format!("{w} low"),
            "median".to_string(),
            format!("{w} high"),
        ]
        .iter()
        .enumerate()
        {
            for (k, t) in cond(name).trajectories.iter().enumerate() {
                let pts = t
                    .iter()
                    .map(|p| {
                        let n = course.nearest(p[0], p[1]);
                        (n.station - s_obs, n.lateral)
                    })
                    .collect();
                out.push(Series {
                    label: if k == 0 {
                        format!(
                            "{name} ({:.3})",
                            cond(name).params[if w == "A" { 0 } else { 1 }]
                        )
                    } else {
                        String::new()
                    },
                    points: pts,
                    color: Some([0, 2, 4][i]),
                    width: 1,
                    markers: false,
                });
            }
        }
        out.push(Series {
            label: "obstacle".into(),
            points: vec![(0.0, 0.0)],
            color: Some(usize::MAX),
            width: 3,
            markers: true,
        });
        out
    };
    for w in ["A", "B"] {
        let lp = LinePlot {
            title: format!(
                "{w}: {} trajectories per condition around obstacle {}",
                cond("median").trajectories.len(),
                ch.obstacle + 1
            ),
            panels: vec![(
                "".into(),
                "distance along the course from the obstacle (m)".into(),
                "lateral offset from the centre line (m)".into(),
                lateral(w),
            )],
        };
        both(&dir.join(format!("characterize-{w}")), |p| {
            line_plot(&lp, p, (1200, 600))
        })?;
    }
    let mut accel = Vec::new();
    for (i, name) in ["D low", "median", "D high"].iter().enumerate() {
        let c = cond(name);
        for (k, a) in c.accels.iter().enumerate() {
            accel.push(Series {
                label: if k == 0 {
                    format!("{name} ({:.3}), var {:.3}", c.params[3], c.accel_var)
                } else {
                    String::new()
                },
                points: a
                    .iter()
                    .enumerate()
                    .map(|(s, u)| (s as f64 * dt, *u))
                    .collect(),
                color: Some([0, 2, 4][i]),
                width: 1,
                markers: false,
            });
        }
    }
    let lp = LinePlot {
        title: "D: drawn accelerations u1".into(),
        panels: vec![("".into(), "time (s)".into(), "u1 (m/s^2)".into(), accel)],
    };
    both(&dir.join("characterize-D"), |p| {
        line_plot(&lp, p, (1200, 600))
    })?;
    let turn: Vec<Series> = ["E low", "median", "E high"]
        .iter()
        .enumerate()
        .map(|(i, name)| {
            let c = cond(name);
            Series {
                label: format!("{name} ({:.3})", c.params[4]),
                points: c
                    .turn_profile
                    .iter()
                    .enumerate()
                    .map(|(s, u)| (s as f64, *u))
                    .collect(),
                color: Some([0, 2, 4][i]),
                width: 2,
                markers: false,
            }
        })
        .collect();
    let lp = LinePlot {
        title: "E: mean |turn rate| per time step".into(),
        panels: vec![(
            "".into(),
            "time step".into(),
            "mean |u2| (rad/s)".into(),
            turn,
        )],
    };
    both(&dir.join("characterize-E"), |p| {
        line_plot(&lp, p, (1200, 600))
    })
}

/// Grouped bars (the SUMO comparison).
pub fn comparison_bars(
    title: &str,
    groups: &[String],
    panels: &[(String, Vec<f64>)],
    stem: &Path,
) -> Result<()> {
    both(stem, |p| bar_panels(title, groups, panels, p, (1400, 900)))
}
