//! Fitting one trial (or one obstacle segment of it): preview-time selection, the obstacle
//! kernel width profile, and the final fit with uncertainty.
//!
//! The preview time is chosen first, at the course's kernel width, by maximising the
//! profile log-likelihood over the requested values ([`Search`]); if a width search is
//! requested, the width is then chosen at that preview time; the final fit with standard
//! errors and profile intervals is made at the chosen pair. Fits along the width profile
//! start from the previous fit's weights, which saves Newton iterations; fits along the
//! preview profile start from their own coarse fit (see [`fit`]), which is cheaper: the
//! weights change a lot from one preview time to the next (on a typical log `A` falls
//! from 3.0 to 0.5 and `E` from 100 to 38 between 0.6 s and 1.2 s), and from the
//! neighbour's optimum the Newton iterations take longer than the coarse fit costs.

use riskfield_model::RiskField;

use crate::dataset::Dataset;
use crate::driving::{build_dataset, with_kernel_width, Sample};
use crate::error::FitError;
use crate::estimate::{fit, Estimate, FitOptions};
use crate::profile1d::{maximize, Profile, Search};
use crate::solver::Observer;

/// Options of [`fit_trial`].
#[derive(Debug, Clone)]
pub struct TrialOptions {
    /// How to choose the preview time.
    pub preview: Search,
    /// How to choose the obstacle kernel width; `None` keeps the course's.
    pub width: Option<Search>,
    /// Options of each fit (`intervals` applies to the final fit only).
    pub fit: FitOptions,
}

impl Default for TrialOptions {
    fn default() -> Self {
        TrialOptions { preview: Search::Fixed(1.2), width: None, fit: FitOptions::default() }
    }
}

/// The result of [`fit_trial`].
#[derive(Debug, Clone)]
pub struct TrialFit {
    /// The final fit.
    pub estimate: Estimate,
    /// Chosen preview time (s).
    pub preview: f64,
    /// Kernel width used (m).
    pub width: f64,
    /// Log-likelihood over the preview times tried.
    pub preview_profile: Profile<()>,
    /// Log-likelihood over the widths tried, if a width search was asked for.
    pub width_profile: Option<Profile<()>>,
    /// Grid controls per sample.
    pub controls: usize,
}

/// Where the next fit along a profile starts: the identified weights of this one, zero for
/// the others (whose value, possibly enormous, would be a poor start elsewhere).
fn finite_start(est: &Estimate) -> Vec<f64> {
    est.weights.iter().map(|w| w.value.filter(|v| v.is_finite()).unwrap_or(0.0)).collect()
}

fn strip<T>(p: Profile<T>) -> (Profile<()>, T) {
    let Profile { best, best_result, points, on_edge, range } = p;
    (Profile { best, best_result: (), points, on_edge, range }, best_result)
}

/// Fits `samples` under `field` (whose preview time and kernel width the options may
/// override). `observer` sees the Newton iterations of the final fit.
pub fn fit_trial<O: Observer + ?Sized>(
    field: &RiskField,
    samples: &[Sample],
    opts: &TrialOptions,
    observer: &mut O,
) -> Result<TrialFit, FitError> {
    opts.preview.validate("preview time")?;
    if let Some(w) = &opts.width {
        w.validate("obstacle kernel width")?;
    }
    let parallel = opts.fit.parallel;
    if let (Search::Fixed(p), None) = (&opts.preview, &opts.width) {
        // Nothing to choose: one data set, one fit.
        let f = field.with_preview(*p)?;
        let data = build_dataset(&f, samples, parallel)?;
        let estimate = fit(&data, &opts.fit, observer)?;
        let profile = Profile {
            best: *p,
            best_result: (),
            points: vec![crate::profile1d::Point { value: *p, loglik: estimate.loglik }],
            on_edge: false,
            range: (*p, *p),
        };
        return Ok(TrialFit {
            estimate,
            preview: *p,
            width: field.course().obstacle_diameter(),
            preview_profile: profile,
            width_profile: None,
            controls: field.grid().len(),
        });
    }
    let quick = FitOptions { intervals: false, ..opts.fit.clone() };

    // 1. Preview time at the course's width.
    let base_width = field.course().obstacle_diameter();
    let pprof = maximize(&opts.preview, |p| {
        let f = field.with_preview(p)?;
        let data = build_dataset(&f, samples, parallel)?;
        let est = fit(&data, &quick, &mut ())?;
        Ok((est.loglik, (data, est)))
    })?;
    let preview = pprof.best;
    let (preview_profile, (mut data, mut est)) = strip(pprof);

    // 2. Kernel width at that preview time.
    let mut width = base_width;
    let mut width_profile = None;
    if let Some(ws) = &opts.width {
        let at_p = field.with_preview(preview)?;
        let mut start_w = Some(finite_start(&est));
        let wprof = maximize(ws, |w| {
            let f = with_kernel_width(&at_p, w)?;
            let d = build_dataset(&f, samples, parallel)?;
            let e = fit(&d, &FitOptions { start: start_w.clone(), ..quick.clone() }, &mut ())?;
            start_w = Some(finite_start(&e));
            Ok((e.loglik, (d, e)))
        })?;
        width = wprof.best;
        let (wp, (d, e)) = strip(wprof);
        data = d;
        est = e;
        width_profile = Some(wp);
    }

    // 3. The final fit with uncertainty, started at the profile's answer (without
    // intervals the profile's own fit at the best value is the answer).
    let estimate = if opts.fit.intervals {
        let final_opts = FitOptions { start: Some(finite_start(&est)), ..opts.fit.clone() };
        let mut e = fit(&data, &final_opts, observer)?;
        // Count the Newton iterations that found the answer, not just the polishing ones.
        e.iterations += est.iterations;
        e
    } else {
        est
    };
    Ok(TrialFit { estimate, preview, width, preview_profile, width_profile, controls: field.grid().len() })
}

/// Builds the data set of `samples` at the given preview time and width (for callers that
/// want the likelihood data itself, e.g. benchmarks).
pub fn dataset_at(field: &RiskField, samples: &[Sample], preview: f64, width: Option<f64>, parallel: bool) -> Result<Dataset, FitError> {
    let f = field.with_preview(preview)?;
    let f = match width {
        Some(w) => with_kernel_width(&f, w)?,
        None => f,
    };
    build_dataset(&f, samples, parallel)
}
