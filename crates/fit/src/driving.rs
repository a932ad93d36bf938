//! From driving logs to likelihood data: controls, features and segments.
//!
//! ## Controls
//! A sample is a log row's state and the grid control applied from that row on. When the
//! log records `u1, u2`, each is snapped to the nearest grid control
//! ([`ControlGrid::nearest`]). When it does not, they are derived from the states
//! ([`derive_controls`]) by forward differences, which is exactly how the model's own
//! sampler moves from one row to the next:
//!
//! ```text
//! u1_i = (v_{i+1} - v_i) / (t_{i+1} - t_i)
//! u2_i = wrap(psi_{i+1} - psi_i) / (t_{i+1} - t_i)      wrap to (-pi, pi]
//! ```
//!
//! for rows `i = 0 .. n-2` (the last row has no successor and is not a sample). With a
//! smoothing window of `W > 1` rows, each rate is the mean of the `W` forward differences
//! centred on row `i` (`(W-1)/2` before, `W/2` after, truncated at the ends of the log),
//! which suppresses the sample-to-sample noise of 60 Hz recordings. The derived control is
//! then snapped to the grid; controls outside the grid's range are clamped to its edge and
//! counted in [`Samples::clipped`].
//!
//! ## Segments
//! The paper fits "the data from each obstacle". [`segment_by_obstacles`] splits a trial at
//! the midpoints, in station along the centre line, between consecutive obstacles: with
//! obstacles at stations `s_1 < ... < s_m`, segment `k` holds the samples whose station lies
//! in `[ (s_{k-1} + s_k)/2, (s_k + s_{k+1})/2 )`, the first segment starting at `-inf`
//! and the last ending at `+inf`. Each segment contains exactly one obstacle.

use riskfield_model::{
    Control, ControlGrid, Course, FeatureMatrix, LogRow, RiskField, RiskKind, Scene, Scratch,
    State, Traffic,
};

use crate::dataset::Dataset;
use crate::error::FitError;

/// One observation: the state and the index of the grid control applied there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Time of the row (s).
    pub t: f64,
    /// State at that time.
    pub state: State,
    /// Grid control index.
    pub control: usize,
}

/// Samples of a trial and how their controls were obtained.
#[derive(Debug, Clone, PartialEq)]
pub struct Samples {
    /// The samples, in time order.
    pub samples: Vec<Sample>,
    /// Whether controls were derived from the states (the log had no `u1, u2`).
    pub derived: bool,
    /// Smoothing window used for derivation (rows).
    pub window: usize,
    /// Samples whose control lay outside the grid's range before snapping.
    pub clipped: usize,
}

/// Wraps an angle difference to `(-pi, pi]`.
pub fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::PI;
    let mut r = a.rem_euclid(2.0 * PI);
    if r > PI {
        r -= 2.0 * PI;
    }
    r
}

/// Derived controls of rows `0 .. n-1` (see the module docs); `window >= 1`.
pub fn derive_controls(rows: &[LogRow], window: usize) -> Vec<Control> {
    let n = rows.len();
    if n < 2 {
        return Vec::new();
    }
    let w = window.max(1);
    let rates: Vec<(f64, f64)> = rows
        .windows(2)
        .map(|p| {
            let dt = p[1].t - p[0].t;
            (
                (p[1].state.v - p[0].state.v) / dt,
                wrap_angle(p[1].state.psi - p[0].state.psi) / dt,
            )
        })
        .collect();
    let m = rates.len();
    let before = (w - 1) / 2;
    let after = w / 2;
    (0..m)
        .map(|i| {
            let lo = i.saturating_sub(before);
            let hi = (i + after).min(m - 1);
            let cnt = (hi - lo + 1) as f64;
            let (s1, s2) = rates[lo..=hi]
                .iter()
                .fold((0.0, 0.0), |a, r| (a.0 + r.0, a.1 + r.1));
            Control::new(s1 / cnt, s2 / cnt)
        })
        .collect()
}

/// Turns log rows into samples on `grid`. `source` names the data in error messages.
///
/// Rows must have strictly increasing times; at least two samples are needed.
pub fn samples_from_rows(
    rows: &[LogRow],
    grid: &ControlGrid,
    window: usize,
    source: &str,
) -> Result<Samples, FitError> {
    if window == 0 {
        return Err(FitError::Config {
            what: "the smoothing window must be at least 1 row".into(),
        });
    }
    for (i, p) in rows.windows(2).enumerate() {
        if p[1].t.partial_cmp(&p[0].t) != Some(std::cmp::Ordering::Greater) {
            return Err(FitError::TooFewSamples {
                source_name: source.into(),
                what: format!(
                    "time does not increase between data rows {} and {} (t = {} then {})",
                    i + 1,
                    i + 2,
                    p[0].t,
                    p[1].t
                ),
            });
        }
    }
    let have_controls = !rows.is_empty() && rows.iter().all(|r| r.control.is_some());
    let controls: Vec<Control> = if have_controls {
        rows.iter().map(|r| r.control.expect("checked")).collect()
    } else {
        derive_controls(rows, window)
    };
    let needed = if have_controls { 2 } else { 3 };
    if rows.len() < needed {
        let how = if have_controls {
            ""
        } else {
            " (controls are derived from consecutive rows)"
        };
        return Err(FitError::TooFewSamples {
            source_name: source.into(),
            what: format!(
                "only {} data row{}; fitting needs at least {needed}{how}",
                rows.len(),
                if rows.len() == 1 { "" } else { "s" }
            ),
        });
    }
    let (a1, a2) = (grid.u1_axis(), grid.u2_axis());
    let tol1 = 1e-9 * (a1.max() - a1.min()).max(1.0);
    let tol2 = 1e-9 * (a2.max() - a2.min()).max(1.0);
    let mut clipped = 0;
    let samples = controls
        .iter()
        .zip(rows)
        .map(|(&u, r)| {
            if u.u1 < a1.min() - tol1
                || u.u1 > a1.max() + tol1
                || u.u2 < a2.min() - tol2
                || u.u2 > a2.max() + tol2
            {
                clipped += 1;
            }
            Sample {
                t: r.t,
                state: r.state,
                control: grid.nearest(u),
            }
        })
        .collect();
    Ok(Samples {
        samples,
        derived: !have_controls,
        window: if have_controls { 0 } else { window },
        clipped,
    })
}

/// Weight names of the paper's five features.
pub const WEIGHTS: [&str; 5] = ["A", "B", "C", "D", "E"];

/// Road users recorded around the fitted vehicle: each sample's features are taken among the
/// road users of `traffic` that exist at the sample's time ([`Traffic::scene_at`]), leaving
/// out the track whose id is `skip` (the fitted vehicle itself, when the traffic holds it).
/// Only a `path` field sees them.
#[derive(Debug, Clone, Copy)]
pub struct RoadUsers<'a> {
    /// The recorded road users.
    pub traffic: &'a Traffic,
    /// Id of the fitted vehicle's own track, if the traffic holds it.
    pub skip: Option<&'a str>,
}

/// The weight names of `field`'s feature columns: `A..E` under `paper`, `A..F` under `path`,
/// the feature names when extra columns are appended.
pub fn weight_names(field: &RiskField) -> Vec<String> {
    let k = field.n_features();
    let kind = field.kind();
    if kind == RiskKind::Paper && k == WEIGHTS.len()
        || kind == RiskKind::Path && k == kind.weight_names().len()
    {
        kind.weight_names().iter().map(|s| s.to_string()).collect()
    } else {
        field.feature_names()
    }
}

/// The likelihood data of `samples` under `field`: the features of every grid control at
/// each sample's state. Computed in parallel over samples when `parallel`.
pub fn build_dataset(
    field: &RiskField,
    samples: &[Sample],
    parallel: bool,
) -> Result<Dataset, FitError> {
    build_dataset_among(field, samples, None, parallel)
}

/// [`build_dataset`] among recorded road users: sample `i`'s features are
/// `field.features_in(state_i, scene at t_i)`. Without road users (`None`) the numbers are
/// exactly [`build_dataset`]'s (the features without a scene).
pub fn build_dataset_among(
    field: &RiskField,
    samples: &[Sample],
    users: Option<RoadUsers<'_>>,
    parallel: bool,
) -> Result<Dataset, FitError> {
    let names = weight_names(field);
    let n = field.grid().len();
    let observed: Vec<usize> = samples.iter().map(|s| s.control).collect();
    let mut d = Dataset::new(names);
    d.set_descriptions(field.feature_names());
    // Grid controls are `u1`-major: runs of `u2`'s count share `u1` (the speed term).
    d.set_control_runs(field.grid().u2_axis().count());
    d.fill_uniform(
        n,
        &observed,
        parallel,
        || (Scratch::default(), FeatureMatrix::new(), Scene::new()),
        |i, st| {
            let (scratch, fm, scene) = st;
            match users {
                None => field.features(&samples[i].state, scratch, fm),
                Some(u) => {
                    u.traffic.scene_at(samples[i].t, u.skip, scene);
                    field.features_in(&samples[i].state, scene, scratch, fm);
                }
            }
            fm.as_slice()
        },
    )?;
    Ok(d)
}

/// One group of a pooled fit: samples scored under their own field (their own course, e.g.
/// one lane of one vehicle), among their own road users. Every group of a pool has the same
/// model kind, grid and feature columns; only the courses (and road users) differ.
#[derive(Debug, Clone)]
pub struct Group<'a> {
    /// The field of these samples.
    pub field: RiskField,
    /// The samples.
    pub samples: &'a [Sample],
    /// Their road users.
    pub users: Option<RoadUsers<'a>>,
}

/// The likelihood data of a pool of groups: the samples of every group in order, each with
/// its own group's features. One group gives exactly [`build_dataset_among`]'s numbers.
pub fn build_dataset_groups(groups: &[Group<'_>], parallel: bool) -> Result<Dataset, FitError> {
    let Some(first) = groups.first() else {
        return Err(FitError::Config {
            what: "a pooled fit needs at least one group of samples".into(),
        });
    };
    if let [g] = groups {
        return build_dataset_among(&g.field, g.samples, g.users, parallel);
    }
    let n = first.field.grid().len();
    for g in groups {
        if g.field.grid() != first.field.grid()
            || g.field.kind() != first.field.kind()
            || g.field.n_features() != first.field.n_features()
        {
            return Err(FitError::Config { what: "the groups of a pooled fit must share the model, the control grid and the features".into() });
        }
    }
    // Global sample index -> (group, index in group).
    let mut index: Vec<(u32, u32)> = Vec::new();
    for (k, g) in groups.iter().enumerate() {
        index.extend((0..g.samples.len()).map(|i| (k as u32, i as u32)));
    }
    let observed: Vec<usize> = index
        .iter()
        .map(|&(k, i)| groups[k as usize].samples[i as usize].control)
        .collect();
    let mut d = Dataset::new(weight_names(&first.field));
    d.set_descriptions(first.field.feature_names());
    d.set_control_runs(first.field.grid().u2_axis().count());
    d.fill_uniform(
        n,
        &observed,
        parallel,
        || (Scratch::default(), FeatureMatrix::new(), Scene::new()),
        |j, st| {
            let (scratch, fm, scene) = st;
            let (k, i) = index[j];
            let g = &groups[k as usize];
            let s = &g.samples[i as usize];
            match g.users {
                None => g.field.features(&s.state, scratch, fm),
                Some(u) => {
                    u.traffic.scene_at(s.t, u.skip, scene);
                    g.field.features_in(&s.state, scene, scratch, fm);
                }
            }
            fm.as_slice()
        },
    )?;
    Ok(d)
}

/// A risk field like `field` but with obstacle kernel width `width` (the course's
/// `obstacle_diameter`, which is `d_o` in `exp(-do^2 / d_o^2)`).
pub fn with_kernel_width(field: &RiskField, width: f64) -> Result<RiskField, FitError> {
    Ok(field.with_obstacle_diameter(width)?)
}

/// One obstacle encounter of a trial.
#[derive(Debug, Clone, PartialEq)]
pub struct Segment {
    /// Obstacle index in the course file.
    pub obstacle: usize,
    /// Station range `[start, end)` of the segment (infinite at the ends).
    pub stations: (f64, f64),
    /// Indices of the samples in the segment, in time order.
    pub samples: Vec<usize>,
}

/// Splits samples at the station midpoints between consecutive obstacles (see the module
/// docs). Segments without samples are kept (with an empty list) so that indices match
/// obstacles; a course without obstacles gives one segment with every sample and
/// `obstacle == usize::MAX`.
pub fn segment_by_obstacles(course: &Course, samples: &[Sample]) -> Vec<Segment> {
    let st = course.obstacle_stations();
    let mut order: Vec<usize> = (0..st.len()).collect();
    order.sort_by(|&a, &b| st[a].total_cmp(&st[b]));
    if order.is_empty() {
        return vec![Segment {
            obstacle: usize::MAX,
            stations: (f64::NEG_INFINITY, f64::INFINITY),
            samples: (0..samples.len()).collect(),
        }];
    }
    let bounds: Vec<f64> = order
        .windows(2)
        .map(|p| 0.5 * (st[p[0]] + st[p[1]]))
        .collect();
    let mut segs: Vec<Segment> = order
        .iter()
        .enumerate()
        .map(|(k, &o)| Segment {
            obstacle: o,
            stations: (
                if k == 0 {
                    f64::NEG_INFINITY
                } else {
                    bounds[k - 1]
                },
                if k + 1 == order.len() {
                    f64::INFINITY
                } else {
                    bounds[k]
                },
            ),
            samples: Vec::new(),
        })
        .collect();
    for (i, s) in samples.iter().enumerate() {
        let station = course.station(s.state.x, s.state.y);
        let k = bounds.partition_point(|&b| b <= station);
        segs[k].samples.push(i);
    }
    segs
}
