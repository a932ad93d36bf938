//! The evaluation protocol of the paper's section "Evaluating Driver Models", and a baseline.
//!
//! For each trial without a collision:
//!
//! 1. The log is thinned to the fitting rate (every `k`-th row, `k = round(fit_dt / dt_log)`;
//!    0.1 s by default, the drivers' decision step) and its controls are taken from the log or
//!    derived from the states ([`riskfield_fit::driving::samples_from_rows`]).
//! 2. The samples are split into obstacle segments at the station midpoints between
//!    obstacles ([`riskfield_fit::driving::segment_by_obstacles`]). The first two segments are
//!    the training data; the held-out data start at the first sample of the third segment.
//! 3. The weights are fitted by maximum likelihood at each preview time of the grid (the
//!    paper's 0.6, 0.8, 1.0, 1.2 s) and the best one is kept. A weight that runs to infinity
//!    (the observed control always minimises its feature) is capped at [`WEIGHT_CAP`].
//! 4. From the first held-out state, `n_samples` (100) trajectories are drawn with the fitted
//!    driver (Algorithm 1, step `fit_dt`). At each time the median `x` and the median `y` over
//!    the trajectories form the predicted point; its error at horizon `h` is the distance from
//!    that point to the polyline of the whole held-out trajectory (the logged rows from the
//!    first held-out time on), as in the paper. The speed error at `h` is
//!    `|median v(h) - v_log(t0 + h)|`, the logged speed linearly interpolated.
//! 5. The baseline predicts from the same state with constant speed and constant turn rate,
//!    the turn rate being the mean over the last `baseline_window` seconds before the start
//!    (heading change over that window divided by its length), and is measured the same way.
//!
//! A horizon beyond the end of the log gives no number for that trial. A trial that lacks
//! training samples in either of its first two segments, or has no held-out data, is
//! skipped with the reason ([`Outcome::Skipped`]).

use std::sync::Arc;

use rayon::prelude::*;
use riskfield_fit::driving::{samples_from_rows, segment_by_obstacles, wrap_angle, Sample};
use riskfield_fit::profile1d::Search;
use riskfield_fit::trial::{fit_trial, TrialOptions};
use riskfield_fit::FitOptions;
use riskfield_model::{
    propagate, Control, ControlGrid, Course, LogRow, Model, ObstacleTerm, RiskField, RiskParams,
    Sampler, State, Workspace,
};
use serde::Serialize;

use crate::{mix_seed, Result, StudyError};

/// Weights that run to infinity are replaced by this value when sampling.
pub const WEIGHT_CAP: f64 = 1000.0;

/// Options of the protocol.
#[derive(Debug, Clone)]
pub struct ProtocolOptions {
    /// Fitting and sampling step (s).
    pub fit_dt: f64,
    /// Smoothing window (rows) when controls are derived from the states.
    pub window: usize,
    /// Preview times tried (s).
    pub previews: Vec<f64>,
    /// Horizons of the position errors (s).
    pub horizons: Vec<f64>,
    /// Horizons of the speed errors (s).
    pub speed_horizons: Vec<f64>,
    /// Trajectories sampled per trial.
    pub n_samples: usize,
    /// Obstacle term of the fitted driver.
    pub obstacle_term: ObstacleTerm,
    /// Turn-rate window of the baseline (s).
    pub baseline_window: f64,
    /// Fewest training samples in each of the first two segments.
    pub min_segment_samples: usize,
    /// Seed of the sampled trajectories.
    pub seed: u64,
    /// Keep the sampled trajectories for plots.
    pub keep_fans: bool,
    /// Evaluate trials with a collision too (their results carry `collision = true`;
    /// [`without_collisions`] drops them again for the paper's table).
    pub keep_collisions: bool,
}

impl ProtocolOptions {
    /// Checks the settings a trial's evaluation divides by or takes a median over.
    pub fn check(&self) -> Result<()> {
        if self.n_samples == 0 {
            return Err(StudyError::Invalid(
                "the evaluation needs at least 1 sampled trajectory per trial (--samples), got 0"
                    .into(),
            ));
        }
        if self.window == 0 {
            return Err(StudyError::Invalid(
                "the smoothing window (--window) must be at least 1 row".into(),
            ));
        }
        if !(self.fit_dt.is_finite() && self.fit_dt > 0.0) {
            return Err(StudyError::Invalid(format!(
                "the fitting step {} s must be positive and finite",
                self.fit_dt
            )));
        }
        Ok(())
    }
}

impl Default for ProtocolOptions {
    fn default() -> Self {
        ProtocolOptions {
            fit_dt: 0.1,
            window: 1,
            previews: vec![0.6, 0.8, 1.0, 1.2],
            horizons: vec![1.0, 2.0, 5.0, 10.0, 20.0],
            speed_horizons: vec![1.0, 10.0, 20.0],
            n_samples: 100,
            obstacle_term: ObstacleTerm::Paper,
            baseline_window: 0.5,
            min_segment_samples: 20,
            seed: 0,
            keep_fans: false,
            keep_collisions: false,
        }
    }
}

/// A trial to evaluate.
#[derive(Debug, Clone)]
pub struct TrialInput {
    /// Trial id.
    pub id: String,
    /// The log.
    pub rows: Vec<LogRow>,
    /// Whether the driver hit an obstacle (such trials are skipped).
    pub collision: bool,
}

/// The sampled trajectories of one trial, for plots.
#[derive(Debug, Clone, Serialize)]
pub struct Fan {
    /// Times from the start (s).
    pub t: Vec<f64>,
    /// Each sampled trajectory as `[x, y, v]` per time.
    pub samples: Vec<Vec<[f64; 3]>>,
    /// Median `[x, y, v]` per time.
    pub median: Vec<[f64; 3]>,
    /// The baseline `[x, y, v]` per time.
    pub baseline: Vec<[f64; 3]>,
    /// The logged rows over the same span (times from the start).
    pub truth: Vec<[f64; 4]>,
}

/// The result of one evaluated trial.
#[derive(Debug, Clone, Serialize)]
pub struct TrialResult {
    /// Trial id.
    pub id: String,
    /// Whether the driver hit an obstacle in this trial.
    pub collision: bool,
    /// Chosen preview time (s).
    pub preview: f64,
    /// Fitted weights A..E used for sampling (capped).
    pub params: [f64; 5],
    /// Weights the training data did not identify, with the reason.
    pub unidentified: Vec<String>,
    /// Training samples.
    pub train_samples: usize,
    /// Log time of the first held-out state (s).
    pub t0: f64,
    /// Held-out duration in the log (s).
    pub held_out: f64,
    /// Model position error per horizon (m).
    pub model: Vec<Option<f64>>,
    /// Baseline position error per horizon (m).
    pub baseline: Vec<Option<f64>>,
    /// Model speed error per speed horizon (m/s).
    pub model_speed: Vec<Option<f64>>,
    /// Baseline speed error per speed horizon (m/s).
    pub baseline_speed: Vec<Option<f64>>,
    /// Trajectories for plots, if kept.
    #[serde(skip)]
    pub fan: Option<Fan>,
}

/// What happened to a trial.
#[derive(Debug, Clone)]
pub enum Outcome {
    /// Evaluated.
    Evaluated(Box<TrialResult>),
    /// Not evaluated, and why.
    Skipped {
        /// Trial id.
        id: String,
        /// One sentence.
        reason: String,
    },
}

impl Outcome {
    /// The trial id.
    pub fn id(&self) -> &str {
        match self {
            Outcome::Evaluated(r) => &r.id,
            Outcome::Skipped { id, .. } => id,
        }
    }
}

/// Every `k`-th row with `k = round(fit_dt / median row spacing)`, at least 1.
pub fn thin(rows: &[LogRow], fit_dt: f64) -> Vec<LogRow> {
    if rows.len() < 3 {
        return rows.to_vec();
    }
    let mut dts: Vec<f64> = rows.windows(2).map(|w| w[1].t - w[0].t).collect();
    dts.sort_by(f64::total_cmp);
    let k = ((fit_dt / dts[dts.len() / 2]).round() as usize).max(1);
    let mut out: Vec<LogRow> = rows.iter().step_by(k).copied().collect();
    // Controls recorded in the log are the ones applied over a row step; after thinning they
    // are no longer the ones between kept rows, so derive them from the states instead.
    if k > 1 {
        for r in out.iter_mut() {
            r.control = None;
        }
    }
    out
}

/// The training and held-out parts of a trial.
#[derive(Debug, Clone)]
pub struct Split {
    /// Thinned samples of the whole trial.
    pub samples: Vec<Sample>,
    /// Indices of samples per obstacle segment, in driving order.
    pub segments: Vec<Vec<usize>>,
}

/// Thins and segments a trial. `Err(reason)` when it cannot be split.
pub fn split_trial(
    course: &Course,
    id: &str,
    rows: &[LogRow],
    opts: &ProtocolOptions,
) -> std::result::Result<Split, String> {
    let grid = ControlGrid::paper_default();
    let thinned = thin(rows, opts.fit_dt);
    let s = samples_from_rows(&thinned, &grid, opts.window, id).map_err(|e| e.to_string())?;
    let segs = segment_by_obstacles(course, &s.samples);
    Ok(Split {
        samples: s.samples,
        segments: segs.into_iter().map(|g| g.samples).collect(),
    })
}

/// Distance from `p` to the polyline `line` (at least one point).
pub fn point_polyline_distance(p: [f64; 2], line: &[[f64; 2]]) -> f64 {
    if line.len() == 1 {
        return (p[0] - line[0][0]).hypot(p[1] - line[0][1]);
    }
    let mut best = f64::INFINITY;
    for w in line.windows(2) {
        let (a, b) = (w[0], w[1]);
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let l2 = dx * dx + dy * dy;
        let t = if l2 > 0.0 {
            (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / l2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let d = (p[0] - a[0] - t * dx).hypot(p[1] - a[1] - t * dy);
        best = best.min(d);
    }
    best
}

/// Logged speed at time `t` (linear interpolation), `None` outside the log.
pub fn speed_at(rows: &[LogRow], t: f64) -> Option<f64> {
    let last = rows.last()?;
    if t < rows[0].t - 1e-9 || t > last.t + 1e-9 {
        return None;
    }
    let j = rows.partition_point(|r| r.t <= t).clamp(1, rows.len() - 1);
    let (a, b) = (&rows[j - 1], &rows[j]);
    let w = if b.t > a.t {
        ((t - a.t) / (b.t - a.t)).clamp(0.0, 1.0)
    } else {
        0.0
    };
    Some(a.state.v + w * (b.state.v - a.state.v))
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Weights to sample with from a fit: infinite ones capped at [`WEIGHT_CAP`].
pub fn usable_weights(values: &[f64]) -> [f64; 5] {
    let mut w = [0.0; 5];
    for (k, v) in values.iter().take(5).enumerate() {
        w[k] = if v.is_finite() {
            v.min(WEIGHT_CAP)
        } else {
            WEIGHT_CAP
        };
    }
    w
}

/// Draws `n` trajectories of `steps` steps from `start` in parallel; trajectory `k` uses seed
/// `mix(seed, k)`. Returns `[x, y, v]` per step (steps + 1 points) and the controls drawn.
pub fn sample_fan(
    model: &Model,
    start: State,
    dt: f64,
    steps: usize,
    n: usize,
    seed: u64,
) -> Vec<(Vec<[f64; 3]>, Vec<Control>)> {
    (0..n)
        .into_par_iter()
        .map(|k| {
            let mut sampler = Sampler::new(mix_seed(seed, k as u64));
            let mut ws = Workspace::default();
            let controls = model.field().grid().controls();
            let mut s = start;
            let mut pts = Vec::with_capacity(steps + 1);
            let mut us = Vec::with_capacity(steps);
            pts.push([s.x, s.y, s.v]);
            for _ in 0..steps {
                let u = controls[sampler.sample(model.decide(&s, &mut ws))];
                s = propagate(&s, u, dt);
                pts.push([s.x, s.y, s.v]);
                us.push(u);
            }
            (pts, us)
        })
        .collect()
}

/// Evaluates one trial (see the module docs).
pub fn evaluate_trial(
    course: &Arc<Course>,
    input: &TrialInput,
    index: usize,
    opts: &ProtocolOptions,
) -> Result<Outcome> {
    opts.check()?;
    let skip = |reason: String| {
        Ok(Outcome::Skipped {
            id: input.id.clone(),
            reason,
        })
    };
    if course.obstacles().len() < 3 {
        return Err(StudyError::Invalid(format!(
            "the course has {} obstacles; the protocol fits on two obstacle segments and predicts the rest, so it needs at least 3",
            course.obstacles().len()
        )));
    }
    if input.collision && !opts.keep_collisions {
        return skip(COLLIDED.into());
    }
    let split = match split_trial(course, &input.id, &input.rows, opts) {
        Ok(s) => s,
        Err(reason) => return skip(reason),
    };
    let (s0, s1) = (split.segments[0].len(), split.segments[1].len());
    if s0 < opts.min_segment_samples || s1 < opts.min_segment_samples {
        return skip(format!(
            "too short: {s0} and {s1} samples in the first two obstacle segments, at least {} each are needed",
            opts.min_segment_samples
        ));
    }
    let Some(&first_held) = split.segments[2..].iter().flatten().min() else {
        return skip(
            "too short: the log ends before the third obstacle segment (no held-out data)".into(),
        );
    };
    let train: Vec<Sample> = split.segments[0]
        .iter()
        .chain(&split.segments[1])
        .map(|&i| split.samples[i])
        .collect();
    let field = RiskField::new(
        course.clone(),
        ControlGrid::paper_default(),
        opts.previews[0],
        opts.obstacle_term,
    )?;
    let topts = TrialOptions {
        preview: Search::Grid(opts.previews.clone()),
        width: None,
        fit: FitOptions {
            intervals: false,
            parallel: false,
            ..FitOptions::default()
        },
    };
    let tf = match fit_trial(&field, &train, &topts, &mut ()) {
        Ok(tf) => tf,
        Err(e) => return skip(format!("the fit on the first two segments failed: {e}")),
    };
    let params = usable_weights(&tf.estimate.values_used());
    let unidentified = tf
        .estimate
        .unidentified()
        .iter()
        .map(|u| u.message.clone())
        .collect();
    let model = Model::new(
        course.clone(),
        ControlGrid::paper_default(),
        RiskParams::from_array(params)?,
        tf.preview,
        opts.obstacle_term,
    )?;

    let start_sample = split.samples[first_held];
    let (t0, start) = (start_sample.t, start_sample.state);
    let held: Vec<LogRow> = input
        .rows
        .iter()
        .filter(|r| r.t >= t0 - 1e-9)
        .copied()
        .collect();
    let line: Vec<[f64; 2]> = held.iter().map(|r| [r.state.x, r.state.y]).collect();
    let t_end = held.last().map(|r| r.t).unwrap_or(t0);

    let h_max = opts
        .horizons
        .iter()
        .chain(&opts.speed_horizons)
        .copied()
        .fold(0.0, f64::max);
    let steps = (h_max / opts.fit_dt).round() as usize;
    let fan = sample_fan(
        &model,
        start,
        opts.fit_dt,
        steps,
        opts.n_samples,
        mix_seed(opts.seed, index as u64),
    );
    let med: Vec<[f64; 3]> = (0..=steps)
        .map(|s| {
            let col = |c: usize| median(&mut fan.iter().map(|(p, _)| p[s][c]).collect::<Vec<_>>());
            [col(0), col(1), col(2)]
        })
        .collect();

    // Baseline: constant speed, constant turn rate from the last observed window.
    let back = split.samples[..first_held]
        .iter()
        .rev()
        .find(|s| t0 - s.t >= opts.baseline_window - 1e-9)
        .or(split.samples[..first_held].first());
    let rate = match back {
        Some(b) if t0 > b.t => wrap_angle(start.psi - b.state.psi) / (t0 - b.t),
        _ => 0.0,
    };
    let base_at = |h: f64| propagate(&start, Control::new(0.0, rate), h);

    let step_of = |h: f64| ((h / opts.fit_dt).round() as usize).min(steps);
    let within = |h: f64| t0 + h <= t_end + 1e-9;
    let model_err = opts
        .horizons
        .iter()
        .map(|&h| {
            within(h)
                .then(|| point_polyline_distance([med[step_of(h)][0], med[step_of(h)][1]], &line))
        })
        .collect();
    let base_err = opts
        .horizons
        .iter()
        .map(|&h| {
            within(h).then(|| {
                let b = base_at(h);
                point_polyline_distance([b.x, b.y], &line)
            })
        })
        .collect();
    let model_speed = opts
        .speed_horizons
        .iter()
        .map(|&h| speed_at(&held, t0 + h).map(|v| (med[step_of(h)][2] - v).abs()))
        .collect();
    let baseline_speed = opts
        .speed_horizons
        .iter()
        .map(|&h| speed_at(&held, t0 + h).map(|v| (start.v - v).abs()))
        .collect();

    let fan = opts.keep_fans.then(|| {
        let t: Vec<f64> = (0..=steps).map(|s| s as f64 * opts.fit_dt).collect();
        Fan {
            baseline: t
                .iter()
                .map(|&h| {
                    let b = base_at(h);
                    [b.x, b.y, b.v]
                })
                .collect(),
            t,
            samples: fan.iter().map(|(p, _)| p.clone()).collect(),
            median: med.clone(),
            truth: held
                .iter()
                .filter(|r| r.t <= t0 + h_max + 1e-9)
                .map(|r| [r.t - t0, r.state.x, r.state.y, r.state.v])
                .collect(),
        }
    });
    Ok(Outcome::Evaluated(Box::new(TrialResult {
        id: input.id.clone(),
        collision: input.collision,
        preview: tf.preview,
        params,
        unidentified,
        train_samples: train.len(),
        t0,
        held_out: t_end - t0,
        model: model_err,
        baseline: base_err,
        model_speed,
        baseline_speed,
        fan,
    })))
}

/// The reason given for a trial left out because of a collision.
pub const COLLIDED: &str = "the driver hit an obstacle";

/// The outcomes with every evaluated trial that had a collision turned into a skip (the
/// paper's rule).
pub fn without_collisions(outcomes: &[Outcome]) -> Vec<Outcome> {
    outcomes
        .iter()
        .map(|o| match o {
            Outcome::Evaluated(r) if r.collision => Outcome::Skipped {
                id: r.id.clone(),
                reason: COLLIDED.into(),
            },
            o => o.clone(),
        })
        .collect()
}

/// Evaluates every trial in parallel, in input order.
pub fn evaluate_all(
    course: &Arc<Course>,
    inputs: &[TrialInput],
    opts: &ProtocolOptions,
) -> Result<Vec<Outcome>> {
    opts.check()?;
    inputs
        .par_iter()
        .enumerate()
        .map(|(i, t)| evaluate_trial(course, t, i, opts))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn polyline_distance() {
        let line = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]];
        assert!((point_polyline_distance([5.0, 2.0], &line) - 2.0).abs() < 1e-12);
        assert!((point_polyline_distance([12.0, 5.0], &line) - 2.0).abs() < 1e-12);
        assert!((point_polyline_distance([-3.0, -4.0], &line) - 5.0).abs() < 1e-12);
    }

    #[test]
    fn thinning_and_speed() {
        let rows: Vec<LogRow> = (0..=120)
            .map(|k| LogRow {
                t: k as f64 / 60.0,
                state: State::new(k as f64, 0.0, k as f64, 0.0),
                control: Some(Control::new(1.0, 0.0)),
            })
            .collect();
        let t = thin(&rows, 0.1);
        assert_eq!(t.len(), 21);
        assert!((t[1].t - 0.1).abs() < 1e-12 && t[1].control.is_none());
        assert!((speed_at(&rows, 0.5).unwrap() - 30.0).abs() < 1e-9);
        assert!((speed_at(&rows, 1.0 / 120.0).unwrap() - 0.5).abs() < 1e-9);
        assert_eq!(speed_at(&rows, 2.5), None);
    }

    #[test]
    fn weights_are_capped() {
        assert_eq!(
            usable_weights(&[1.0, f64::INFINITY, 0.0, 5000.0, 2.0]),
            [1.0, WEIGHT_CAP, 0.0, WEIGHT_CAP, 2.0]
        );
    }
}
