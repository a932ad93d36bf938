//! Table 1: one fit per obstacle encounter of every trial (the paper: 19 trials x 4
//! obstacles = 76 fits), each at the best preview time of the grid, and the 5 / 50 / 95 %
//! quantiles of the weights over the fits.

use std::sync::Arc;

use rayon::prelude::*;
use riskfield_fit::driving::Sample;
use riskfield_fit::profile1d::Search;
use riskfield_fit::report::{FitValues, ParamsTable};
use riskfield_fit::trial::{fit_trial, TrialOptions};
use riskfield_fit::FitOptions;
use riskfield_model::{ControlGrid, Course, RiskField, PARAM_NAMES};
use serde::Serialize;

use crate::protocol::{split_trial, ProtocolOptions, TrialInput};
use crate::Result;

/// One segment fit.
#[derive(Debug, Clone, Serialize)]
pub struct SegmentFit {
    /// Trial id.
    pub trial: String,
    /// Obstacle number in driving order (1-based).
    pub obstacle: usize,
    /// Samples fitted.
    pub samples: usize,
    /// Best preview time (s).
    pub preview: f64,
    /// Weights; `None` where these data do not identify the weight.
    pub weights: FitValues,
    /// Log-likelihood.
    pub loglik: f64,
}

/// Fits every obstacle segment of every trial without a collision. Segments with fewer
/// than `opts.min_segment_samples` samples are left out.
pub fn fit_segments(
    course: &Arc<Course>,
    inputs: &[TrialInput],
    opts: &ProtocolOptions,
) -> Result<Vec<SegmentFit>> {
    let field = RiskField::new(
        course.clone(),
        ControlGrid::paper_default(),
        opts.previews[0],
        opts.obstacle_term,
    )?;
    let mut jobs: Vec<(String, usize, Vec<Sample>)> = Vec::new();
    for t in inputs.iter().filter(|t| !t.collision) {
        let Ok(split) = split_trial(course, &t.id, &t.rows, opts) else {
            continue;
        };
        for (k, seg) in split.segments.iter().enumerate() {
            if seg.len() >= opts.min_segment_samples {
                jobs.push((
                    t.id.clone(),
                    k + 1,
                    seg.iter().map(|&i| split.samples[i]).collect(),
                ));
            }
        }
    }
    let topts = TrialOptions {
        preview: Search::Grid(opts.previews.clone()),
        width: None,
        fit: FitOptions {
            intervals: false,
            parallel: false,
            ..FitOptions::default()
        },
    };
    jobs.par_iter()
        .map(|(trial, obstacle, samples)| {
            let tf = fit_trial(&field, samples, &topts, &mut ())?;
            Ok(SegmentFit {
                trial: trial.clone(),
                obstacle: *obstacle,
                samples: samples.len(),
                preview: tf.preview,
                weights: tf.estimate.weights.iter().map(|w| w.value).collect(),
                loglik: tf.estimate.loglik,
            })
        })
        .collect()
}

/// Table 1 of the fits.
pub fn table1(fits: &[SegmentFit]) -> ParamsTable {
    let values: Vec<FitValues> = fits.iter().map(|f| f.weights.clone()).collect();
    ParamsTable::new(&PARAM_NAMES, &values, &[0.05, 0.5, 0.95])
}

/// Share of fits whose best preview time is `p`, for each preview of the grid.
pub fn preview_shares(fits: &[SegmentFit], previews: &[f64]) -> Vec<(f64, f64)> {
    let n = fits.len().max(1) as f64;
    previews
        .iter()
        .map(|&p| {
            (
                p,
                fits.iter().filter(|f| (f.preview - p).abs() < 1e-9).count() as f64 / n,
            )
        })
        .collect()
}
