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
//!
//! Under the `path` model ([`fit_trial_among`]) the road-user term's time gap `tau` is a
//! third shape parameter. The preview time is chosen first at the field's own `tau`; if a
//! time-gap search is requested, `tau` is then chosen at that preview time (each trial value
//! its own convex fit, started from the previous one's weights); the kernel width, if
//! searched, comes last at the chosen pair. This is one pass of coordinate ascent over
//! (preview, tau, width), not a joint maximum; the profiles in the result show how flat
//! each direction is.
//!
//! A continuous preview search ([`Search::Continuous`]) scans its range at about 49 points
//! before the golden-section refinement, and fits every point with the weights kept within
//! their caps ([`FitOptions::cap_weights`]): the profile is not unimodal (the paper's 0.3 m
//! obstacle kernel, seen at the preview points of a fan of grid controls wider than it,
//! makes B's contribution change from one preview time to the next), and B's estimate
//! running off far beyond its cap at some previews made one-point spikes. With intervals it
//! then reports [`PreviewUncertainty`]: the preview's likelihood-ratio interval and, per
//! weight, the joint (weight, preview) profile interval, the union over the scanned previews
//! inside the preview's interval of their profile intervals measured against the joint
//! maximum ([`FitOptions::reference_loglik`]).
//!
//! A preview grid ([`Search::Grid`], the paper's 0.6, 0.8, 1.0, 1.2 s) of more than one
//! value reports the same, over the grid: the grid's values are fitted again with the
//! weights within their caps, the preview's interval is the hull of the grid values within
//! `chi2_1(level) / 2` of the best, and each weight's joint interval is the union over those
//! values of their profile intervals against the best. The final fit's own `profile_ci`
//! (the interval at the chosen preview, taken as known) is unchanged; it misses the truth
//! when the data prefer a wrong preview by a little and the weights move with the preview
//! (E: 51.0 at 1.0 s against 39.2 at 1.2 s on one log of the fitting chapter's example).

use riskfield_model::RiskField;

use crate::dataset::Dataset;
use crate::driving::{
    build_dataset_among, build_dataset_groups, with_kernel_width, Group, RoadUsers, Sample,
};
use crate::error::FitError;
use crate::estimate::{chi2_1_quantile, fit, Estimate, FitOptions, Interval};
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
        TrialOptions {
            preview: Search::Fixed(1.2),
            width: None,
            fit: FitOptions::default(),
        }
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
    /// The road-user time gap of a `path` fit (`None` under `paper`).
    pub time_gap: Option<TimeGapChoice>,
    /// With a preview search (continuous, or a grid of several values) and intervals: the
    /// preview time's own likelihood-ratio interval and the weights' intervals that include
    /// it.
    pub preview_uncertainty: Option<PreviewUncertainty>,
}

/// The preview time's uncertainty, and the weights' intervals that carry it (see
/// [`fit_trial_among`]): the joint profile likelihood over (weight, preview).
#[derive(Debug, Clone)]
pub struct PreviewUncertainty {
    /// Confidence level.
    pub level: f64,
    /// The joint maximum: the best profile log-likelihood over the previews evaluated
    /// (weights within their caps).
    pub loglik: f64,
    /// The preview's likelihood-ratio interval `{p : max_w loglik(w, p) >= loglik -
    /// chi2_1(level) / 2}` (its hull over the evaluated previews; after a continuous scan
    /// each end is found between an evaluated preview inside and one outside by bisection on
    /// the profile, 8 fits, to 1/256 of the scan step, and taken at the bracket's outer end;
    /// over a grid, the smallest and largest grid value inside).
    pub interval: (f64, f64),
    /// Whether the interval reaches the lower / upper end of the searched range (the data
    /// do not bound the preview there).
    pub open: (bool, bool),
    /// Spacing of the scan the intervals are taken over (s); `None` for a grid, whose
    /// values are the only previews considered.
    pub step: Option<f64>,
    /// The evaluated previews inside the preview's interval (the scan's, per end the
    /// bisection's nearest the crossing, and, when these are fewer than 9, more spread evenly
    /// between the outermost of them): the union is taken over their fits.
    pub previews: Vec<f64>,
    /// Per weight: the smallest interval holding the union over `previews` of the per-preview
    /// profile intervals measured against `loglik` (`None` for a constant feature).
    pub weights: Vec<Option<Interval>>,
}

/// Previews at least that a continuous search's joint intervals are the union over (see
/// [`joint_preview_intervals`]).
const MIN_PREVIEWS: usize = 9;

/// Bisection steps that place an end of the preview's interval between two scan points.
const CROSSING_STEPS: usize = 8;

/// Spacing of the scan of a continuous preview search over `[lo, hi]`: about 49 points,
/// never finer than the tolerance nor coarser than the search's own coarse grid.
fn preview_step(lo: f64, hi: f64, tol: f64, coarse: f64) -> f64 {
    ((hi - lo) / 48.0).max(tol).min(coarse)
}

/// How a `path` fit's time gap `tau` was chosen.
#[derive(Debug, Clone)]
pub struct TimeGapChoice {
    /// The time gap used by the final fit (s).
    pub value: f64,
    /// How it was chosen (`Fixed` when it was given).
    pub search: Search,
    /// Log-likelihood over the time gaps tried (one point when fixed).
    pub profile: Profile<()>,
}

/// Where the next fit along a profile starts: the identified weights of this one, zero for
/// the others (whose value, possibly enormous, would be a poor start elsewhere).
fn finite_start(est: &Estimate) -> Vec<f64> {
    est.weights
        .iter()
        .map(|w| w.value.filter(|v| v.is_finite()).unwrap_or(0.0))
        .collect()
}

/// Feature bytes up to which a profile keeps its best value's data instead of building them
/// again (see [`fit_trial_among`]).
const KEEP_BYTES: usize = 256 << 20;

fn strip<T>(p: Profile<T>) -> (Profile<()>, T) {
    let Profile {
        best,
        best_result,
        points,
        on_edge,
        range,
    } = p;
    (
        Profile {
            best,
            best_result: (),
            points,
            on_edge,
            range,
        },
        best_result,
    )
}

/// Fits `samples` under `field` (whose preview time and kernel width the options may
/// override). `observer` sees the Newton iterations of the final fit.
pub fn fit_trial<O: Observer + ?Sized>(
    field: &RiskField,
    samples: &[Sample],
    opts: &TrialOptions,
    observer: &mut O,
) -> Result<TrialFit, FitError> {
    fit_trial_among(field, samples, None, None, opts, observer)
}

fn fixed_profile(v: f64, loglik: f64) -> Profile<()> {
    Profile {
        best: v,
        best_result: (),
        points: vec![crate::profile1d::Point { value: v, loglik }],
        on_edge: false,
        range: (v, v),
    }
}

/// [`fit_trial`] among recorded road users (`users`, seen by a `path` field) and with the
/// road-user time gap `tau` chosen by `time_gap` (`None`: the field's own; a search needs a
/// `path` field). See the module docs for the order of the choices. With `users` and
/// `time_gap` both `None` this is exactly [`fit_trial`].
pub fn fit_trial_among<O: Observer + ?Sized>(
    field: &RiskField,
    samples: &[Sample],
    users: Option<RoadUsers<'_>>,
    time_gap: Option<&Search>,
    opts: &TrialOptions,
    observer: &mut O,
) -> Result<TrialFit, FitError> {
    fit_trial_pooled(
        &[Group {
            field: field.clone(),
            samples,
            users,
        }],
        time_gap,
        opts,
        observer,
    )
}

/// [`fit_trial_among`] of a pool of groups (each its own course and road users, one set of
/// weights, preview time, time gap and width for all): a population's fit, or one vehicle
/// whose lane changes give it one course per lane. One group is exactly
/// [`fit_trial_among`].
pub fn fit_trial_pooled<O: Observer + ?Sized>(
    groups: &[Group<'_>],
    time_gap: Option<&Search>,
    opts: &TrialOptions,
    observer: &mut O,
) -> Result<TrialFit, FitError> {
    let pool = Pool(groups.to_vec());
    if pool.0.is_empty() {
        return Err(FitError::Config {
            what: "a pooled fit needs at least one group of samples".into(),
        });
    }
    let field = pool.field();
    opts.preview.validate("preview time")?;
    if let Some(w) = &opts.width {
        w.validate("obstacle kernel width")?;
    }
    let path_tau = field.path_risk().map(|r| r.time_gap);
    if let Some(s) = time_gap {
        s.validate("time gap")?;
        if path_tau.is_none() {
            return Err(FitError::Config {
                what: "a time gap is a parameter of the path model only; this field is the paper's"
                    .into(),
            });
        }
    }
    // A fixed time gap replaces the field's; a search starts from the field's.
    let tau_search: Option<Search> = match (time_gap, path_tau) {
        (_, None) => None,
        (Some(s), Some(_)) => Some(s.clone()),
        (None, Some(t)) => Some(Search::Fixed(t)),
    };
    let pool = match &tau_search {
        Some(Search::Fixed(t)) => pool.map(|f| f.with_time_gap(*t))?,
        _ => pool,
    };
    let field = pool.field();
    let parallel = opts.fit.parallel;
    let tau_fixed = !matches!(
        &tau_search,
        Some(Search::Grid(_)) | Some(Search::Continuous { .. })
    );
    if let (Search::Fixed(p), None, true) = (&opts.preview, &opts.width, tau_fixed) {
        // Nothing to choose: one data set, one fit.
        let data = pool.map(|f| f.with_preview(*p))?.build(parallel)?;
        let estimate = fit(&data, &opts.fit, observer)?;
        let time_gap = tau_search.map(|s| {
            let t = field.path_risk().expect("path field").time_gap;
            TimeGapChoice {
                value: t,
                search: s,
                profile: fixed_profile(t, estimate.loglik),
            }
        });
        let profile = fixed_profile(*p, estimate.loglik);
        return Ok(TrialFit {
            estimate,
            preview: *p,
            width: field.course().obstacle_diameter(),
            preview_profile: profile,
            width_profile: None,
            controls: field.grid().len(),
            time_gap,
            preview_uncertainty: None,
        });
    }
    let quick = FitOptions {
        intervals: false,
        ..opts.fit.clone()
    };

    // 1. Preview time at the course's width (and the field's time gap). A continuous
    // search scans its range finely (the profile is not unimodal: see docs/src/fitting.md) and
    // keeps every weight within its cap, so that a weight running off beyond what the data
    // can tell apart at one preview time and not at the next does not make the profile jump.
    let base_width = field.course().obstacle_diameter();
    let (preview_search, pquick) = match &opts.preview {
        Search::Continuous {
            lo,
            hi,
            tol,
            coarse,
        } => (
            Search::Continuous {
                lo: *lo,
                hi: *hi,
                tol: *tol,
                coarse: preview_step(*lo, *hi, *tol, *coarse),
            },
            FitOptions {
                cap_weights: true,
                ..quick.clone()
            },
        ),
        s => (s.clone(), quick.clone()),
    };
    // The best preview's data are kept for the final fit when small; large data are built
    // again instead, so that the best and the current data are never held together.
    let pprof = maximize(&preview_search, |p| {
        let data = pool.map(|f| f.with_preview(p))?.build(parallel)?;
        let est = fit(&data, &pquick, &mut ())?;
        Ok((
            est.loglik,
            ((data.feature_bytes() <= KEEP_BYTES).then_some(data), est),
        ))
    })?;
    let preview = pprof.best;
    let (preview_profile, (mut data, mut est)) = strip(pprof);
    let mut at_p = pool.map(|f| f.with_preview(preview))?;

    // 2. The time gap at that preview time.
    let mut time_gap_choice = None;
    if let Some(ts) = tau_search {
        if let Search::Fixed(t) = ts {
            time_gap_choice = Some(TimeGapChoice {
                value: t,
                search: ts,
                profile: fixed_profile(t, est.loglik),
            });
        } else {
            let mut start_t = Some(finite_start(&est));
            let tprof = maximize(&ts, |tau| {
                let d = at_p.map(|f| f.with_time_gap(tau))?.build(parallel)?;
                let e = fit(
                    &d,
                    &FitOptions {
                        start: start_t.clone(),
                        ..quick.clone()
                    },
                    &mut (),
                )?;
                start_t = Some(finite_start(&e));
                Ok((e.loglik, (d, e)))
            })?;
            let tau = tprof.best;
            let (tp, (d, e)) = strip(tprof);
            data = Some(d);
            est = e;
            at_p = at_p.map(|f| f.with_time_gap(tau))?;
            time_gap_choice = Some(TimeGapChoice {
                value: tau,
                search: ts,
                profile: tp,
            });
        }
    }

    // 3. Kernel width at that preview time (and time gap).
    let mut width = base_width;
    let mut width_profile = None;
    if let Some(ws) = &opts.width {
        let mut start_w = Some(finite_start(&est));
        let wprof = maximize(ws, |w| {
            let d = at_p.map(|f| with_kernel_width(f, w))?.build(parallel)?;
            let e = fit(
                &d,
                &FitOptions {
                    start: start_w.clone(),
                    ..quick.clone()
                },
                &mut (),
            )?;
            start_w = Some(finite_start(&e));
            Ok((e.loglik, (d, e)))
        })?;
        width = wprof.best;
        let (wp, (d, e)) = strip(wprof);
        data = Some(d);
        est = e;
        width_profile = Some(wp);
    }

    // 4. The final fit with uncertainty, started at the profile's answer (without
    // intervals the profile's own fit at the best value is the answer).
    let estimate = if opts.fit.intervals {
        let final_opts = FitOptions {
            start: Some(finite_start(&est)),
            ..opts.fit.clone()
        };
        // Not kept by the preview profile (large data, no later search): built again.
        let data = match data.take() {
            Some(d) => d,
            None => at_p.build(parallel)?,
        };
        let mut e = fit(&data, &final_opts, observer)?;
        // Count the Newton iterations that found the answer, not just the polishing ones.
        e.iterations += est.iterations;
        e
    } else {
        est
    };
    // 5. With a preview search (a grid of more than one value, or continuous): the
    // preview's own interval and the weights' intervals over (weight, preview) jointly.
    let scan = match &preview_search {
        Search::Continuous { coarse, .. } => Some(Scan::Continuous(*coarse)),
        Search::Grid(_) if preview_profile.points.len() > 1 => Some(Scan::Grid),
        _ => None,
    };
    let preview_uncertainty = match (scan, opts.fit.intervals) {
        (Some(scan), true) => {
            let at = match &opts.width {
                Some(_) => at_p.map(|f| with_kernel_width(f, width))?,
                None => at_p.clone(),
            };
            // A grid's profile was fitted without the caps: evaluated again with them, as a
            // continuous scan is.
            let rescan = time_gap_choice
                .as_ref()
                .is_some_and(|t| !matches!(t.search, Search::Fixed(_)))
                || opts.width.is_some()
                || scan == Scan::Grid;
            Some(joint_preview_intervals(
                &at,
                &preview_profile,
                rescan,
                scan,
                &opts.fit,
            )?)
        }
        _ => None,
    };
    Ok(TrialFit {
        estimate,
        preview,
        width,
        preview_profile,
        width_profile,
        controls: field.grid().len(),
        time_gap: time_gap_choice,
        preview_uncertainty,
    })
}

/// What the preview was searched over, for [`joint_preview_intervals`].
#[derive(Debug, Clone, Copy, PartialEq)]
enum Scan {
    /// A continuous range scanned at this spacing (s): the interval's ends are placed
    /// between scan points by bisection.
    Continuous(f64),
    /// A list of values: the preview can only be one of them, and its interval is the hull
    /// of those inside.
    Grid,
}

/// The joint profile likelihood over (weight, preview) on the previews of `profile` (see
/// [`PreviewUncertainty`]). `field` carries the chosen time gap and width; with `rescan`
/// (they were searched after the preview, or the profile is a grid's, fitted without the
/// caps) the profile is first re-evaluated under them, with the caps.
fn joint_preview_intervals(
    pool: &Pool<'_>,
    profile: &Profile<()>,
    rescan: bool,
    scan: Scan,
    fit_opts: &FitOptions,
) -> Result<PreviewUncertainty, FitError> {
    let parallel = fit_opts.parallel;
    let quick = FitOptions {
        intervals: false,
        cap_weights: true,
        bootstrap: None,
        start: None,
        reference_loglik: None,
        ..fit_opts.clone()
    };
    let points: Vec<(f64, f64)> = if rescan {
        let mut v = Vec::with_capacity(profile.points.len());
        for q in &profile.points {
            let d = pool.map(|f| f.with_preview(q.value))?.build(parallel)?;
            v.push((q.value, fit(&d, &quick, &mut ())?.loglik));
        }
        v
    } else {
        profile.points.iter().map(|q| (q.value, q.loglik)).collect()
    };
    let best = points.iter().map(|q| q.1).fold(f64::NEG_INFINITY, f64::max);
    let half = 0.5 * chi2_1_quantile(fit_opts.level);
    let threshold = best - half;
    let inside: Vec<usize> = (0..points.len())
        .filter(|&i| points[i].1 >= threshold)
        .collect();
    if inside.is_empty() {
        return Err(FitError::Config {
            what: "the preview profile has no finite log-likelihood".into(),
        });
    }
    let (first, last) = (inside[0], inside[inside.len() - 1]);
    // The crossing between an inside and an outside point, found on the profile itself: the
    // profile can drop by many units between scan points, where a straight line through the
    // two points misplaces the threshold (it put 1.2 s outside intervals whose fit at 1.2 s
    // was inside). Bisection with a fit at each midpoint, to 1/256 of the scan step; the
    // preview found inside nearest the crossing joins those the weights' intervals are taken
    // over (one more fit with intervals per end).
    let mut extra: Vec<f64> = Vec::new();
    let mut cross = |i: usize, o: usize| -> Result<f64, FitError> {
        let (mut a, mut b) = (points[i].0, points[o].0);
        for _ in 0..CROSSING_STEPS {
            let m = 0.5 * (a + b);
            let d = pool.map(|f| f.with_preview(m))?.build(parallel)?;
            if fit(&d, &quick, &mut ())?.loglik >= threshold {
                a = m;
            } else {
                b = m;
            }
        }
        // The innermost-found preview inside, nearest the crossing, joins the union.
        if a != points[i].0 {
            extra.push(a);
        }
        // The end of the interval: the outer end of the last bracket (conservative by at
        // most its width).
        Ok(b)
    };
    let grid = scan == Scan::Grid;
    let lower = if first > 0 && !grid {
        cross(first, first - 1)?
    } else {
        points[first].0
    };
    let upper = if last + 1 < points.len() && !grid {
        cross(last, last + 1)?
    } else {
        points[last].0
    };
    let mut weights: Vec<Option<Interval>> = Vec::new();
    let opts = FitOptions {
        intervals: true,
        cap_weights: true,
        bootstrap: None,
        start: None,
        reference_loglik: Some(best),
        ..fit_opts.clone()
    };
    let mut start: Option<Vec<f64>> = None;
    let mut previews: Vec<f64> = inside.iter().map(|&i| points[i].0).chain(extra).collect();
    previews.sort_by(f64::total_cmp);
    // A narrow preview interval holds few scan points (near the tires 2 to 4, 0.03 s apart),
    // while the weights move fast with the preview (E by about 10 per 0.1 s): the union
    // over so few previews missed part of the joint interval (issue 22: D covered in 53 of
    // 60 logs, C in 54). After a continuous scan the union is taken over at least
    // `MIN_PREVIEWS` previews spread evenly between the outermost ones inside.
    if let (Scan::Continuous(_), Some(&p0), Some(&p1)) = (scan, previews.first(), previews.last()) {
        if previews.len() < MIN_PREVIEWS && p1 > p0 {
            let h = (p1 - p0) / (MIN_PREVIEWS - 1) as f64;
            let more: Vec<f64> = (1..MIN_PREVIEWS - 1)
                .map(|i| p0 + h * i as f64)
                .filter(|q| previews.iter().all(|p| (p - q).abs() > 0.5 * h))
                .collect();
            previews.extend(more);
            previews.sort_by(f64::total_cmp);
        }
    }
    let mut used = Vec::with_capacity(previews.len());
    for &p in &previews {
        let d = pool.map(|f| f.with_preview(p))?.build(parallel)?;
        // Neighbouring previews have nearby weights: start from the previous answer.
        let e = fit(
            &d,
            &FitOptions {
                start: start.take(),
                ..opts.clone()
            },
            &mut (),
        )?;
        start = Some(finite_start(&e));
        if weights.is_empty() {
            weights = vec![None; e.weights.len()];
        }
        // A preview added between two inside can itself fall outside (the profile is rough):
        // it holds no weight within the threshold.
        if e.loglik < threshold {
            continue;
        }
        used.push(p);
        for (u, w) in weights.iter_mut().zip(&e.weights) {
            let Some(iv) = w.interval else { continue };
            *u = Some(match *u {
                None => iv,
                Some(o) => {
                    let upper = match (o.upper, iv.upper) {
                        (Some(a), Some(b)) => Some(a.max(b)),
                        _ => None,
                    };
                    Interval {
                        lower: o.lower.min(iv.lower),
                        upper,
                        unbounded_above: upper.is_none(),
                    }
                }
            });
        }
    }
    Ok(PreviewUncertainty {
        level: fit_opts.level,
        loglik: best,
        interval: (lower, upper),
        open: (first == 0, last + 1 == points.len()),
        step: match scan {
            Scan::Continuous(step) => Some(step),
            Scan::Grid => None,
        },
        previews: used,
        weights,
    })
}

/// The groups of a fit with their fields, transformed together.
#[derive(Clone)]
struct Pool<'a>(Vec<Group<'a>>);

impl<'a> Pool<'a> {
    /// The first group's field (kind, grid, path parameters and width are shared).
    fn field(&self) -> &RiskField {
        &self.0[0].field
    }

    /// Every group's field transformed by `f`.
    fn map<E: Into<FitError>>(
        &self,
        f: impl Fn(&RiskField) -> Result<RiskField, E>,
    ) -> Result<Pool<'a>, FitError> {
        let mut v = Vec::with_capacity(self.0.len());
        for g in &self.0 {
            v.push(Group {
                field: f(&g.field).map_err(Into::into)?,
                samples: g.samples,
                users: g.users,
            });
        }
        Ok(Pool(v))
    }

    /// The pool's likelihood data.
    fn build(&self, parallel: bool) -> Result<Dataset, FitError> {
        build_dataset_groups(&self.0, parallel)
    }
}

/// Builds the data set of `samples` at the given preview time and width (for callers that
/// want the likelihood data itself, e.g. benchmarks).
pub fn dataset_at(
    field: &RiskField,
    samples: &[Sample],
    preview: f64,
    width: Option<f64>,
    parallel: bool,
) -> Result<Dataset, FitError> {
    let f = field.with_preview(preview)?;
    let f = match width {
        Some(w) => with_kernel_width(&f, w)?,
        None => f,
    };
    build_dataset_among(&f, samples, None, parallel)
}
