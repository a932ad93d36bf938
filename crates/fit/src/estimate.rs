//! Maximum-likelihood estimation with identification checks and uncertainty.
//!
//! [`fit`] takes a [`Dataset`] and returns an [`Estimate`]: the weights maximising the
//! likelihood subject to `w >= 0`, each with a verdict on whether these data identify it.
//!
//! Identification is decided before any number is printed:
//!
//! * **Constant feature.** If a feature never varies across the controls of any sample,
//!   the likelihood does not depend on its weight at all ([`Reason::Constant`]).
//! * **Runs to infinity.** If in every sample the observed control has the smallest value
//!   of a feature (`asymptotic_slope == 0` in [`FeatureStats`]), the likelihood rises
//!   monotonically with that weight and has no finite maximiser ([`Reason::RunsToInfinity`]).
//!   The other weights are then estimated at the limit, which is the same likelihood with
//!   every control that is worse in this feature than the observed one removed
//!   ([`Dataset::restrict_to_ties`]): the supremum of the likelihood is attained there.
//! * **Unbounded above.** Otherwise the maximiser is finite, but the 95 % profile-likelihood
//!   interval may reach the cap `unbounded_scale / max_spread` (the weight at which even
//!   the sample with the largest spread of this feature puts a factor `exp(-scale)`
//!   between its most and least exposed control): the data cannot tell a large weight from
//!   an enormous one ([`Reason::UnboundedAbove`]). This is the paper's B on a typical trial.
//!
//! Standard errors come from the inverse of the observed information (the Hessian of the
//! negative log-likelihood) over the weights strictly inside their bounds; weights at zero
//! get none (their uncertainty is one-sided, which the profile interval expresses).
//! Profile-likelihood intervals `{w_k : 2 (p_k(w_k) - NLL*) <= chi2_1(level)}` are found by
//! safeguarded Newton iteration on the profile, whose derivative is the gradient component
//! at the inner optimum (envelope theorem).

use nalgebra::DMatrix;
use serde::Serialize;

use crate::dataset::{Dataset, FeatureStats};
use crate::error::FitError;
use crate::problem::NegLogLik;
use crate::solver::{Bounds, IterState, Observer, ProjectedNewton, Solution, Status};

/// Options of [`fit`].
#[derive(Debug, Clone)]
pub struct FitOptions {
    /// KKT tolerance relative to the largest possible gradient component (the sum over
    /// samples of each feature's spread across controls).
    pub tol: f64,
    /// Newton iteration limit.
    pub max_iter: usize,
    /// Compute profile-likelihood intervals (the costly part of a fit).
    pub intervals: bool,
    /// Confidence level of the intervals.
    pub level: f64,
    /// A weight times the largest spread of its feature across controls beyond which the
    /// data are said not to bound the weight (see the module docs).
    pub unbounded_scale: f64,
    /// Starting point (defaults to zero).
    pub start: Option<Vec<f64>>,
    /// Evaluate the likelihood in parallel with rayon.
    pub parallel: bool,
    /// Calibrate the profile intervals by a conditional parametric bootstrap (see
    /// [`Bootstrap`]); `None` uses the chi-square(1) quantile.
    pub bootstrap: Option<Bootstrap>,
    /// Keep every weight within its cap `unbounded_scale / max_spread` (see the module
    /// docs): the maximum is then taken over the range of values the data can tell apart.
    /// Used along a preview profile, where a weight running far beyond its cap at one
    /// preview time and not at the next would make the profile jump.
    pub cap_weights: bool,
    /// Measure the profile intervals against this log-likelihood instead of this fit's own
    /// maximum (when it is higher): the joint maximum over a shape parameter such as the
    /// preview time, so that the union over its values of these intervals is the joint
    /// profile-likelihood interval.
    pub reference_loglik: Option<f64>,
}

/// A conditional parametric bootstrap of the likelihood-ratio statistic.
///
/// Each replicate keeps every sample's state (its feature matrix) and re-draws the observed
/// control from the fitted policy at that state, `P(j) ~ exp(-w_hat . G_j)` (weights beyond
/// their cap are simulated at the cap), then refits. For each weight `k` it records the
/// likelihood-ratio statistic of the replicate at the value that generated it,
/// `2 (p_k(w_hat_k) - NLL*)`; the `level` quantile of these over the replicates replaces
/// the chi-square(1) quantile in that weight's profile interval (never going below it:
/// the calibration only widens). This is the calibrated profile likelihood; it keeps the
/// nominal coverage where the chi-square approximation fails (a weight at its bound, a
/// feature that varies in a handful of samples). The replicates' estimates also give
/// percentile intervals ([`BootstrapInfo::percentile`]). Deterministic for a seed
/// (replicate `r` draws from `Sampler::new(seed + r)`); it costs `replicates * (K + 1)`
/// warm-started convex fits.
#[derive(Debug, Clone, PartialEq)]
pub struct Bootstrap {
    /// Number of replicates.
    pub replicates: usize,
    /// Seed of the control draws.
    pub seed: u64,
}

/// One weight's bootstrap calibration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BootstrapInfo {
    /// The `level` quantile of the replicates' likelihood-ratio statistics at the
    /// generating value (compare the chi-square(1) quantile, 3.84 at 95 %).
    pub lr_quantile: f64,
    /// The critical value used for the interval: `max(lr_quantile, chi2_1(level))`.
    pub critical: f64,
    /// Percentile interval of the replicates' estimates (`(1 - level) / 2` and
    /// `(1 + level) / 2` quantiles; the upper end infinite when more than that share of the
    /// replicates run beyond the cap).
    pub percentile: (f64, f64),
    /// Replicates used.
    pub replicates: usize,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            tol: 1e-10,
            max_iter: 200,
            intervals: true,
            level: 0.95,
            unbounded_scale: 1000.0,
            start: None,
            parallel: true,
            bootstrap: None,
            cap_weights: false,
            reference_loglik: None,
        }
    }
}

/// Why a weight is not identified.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "reason", rename_all = "snake_case")]
pub enum Reason {
    /// Its feature never varies across the controls of any sample.
    Constant,
    /// The observed control always has the smallest value of its feature: the likelihood
    /// rises for ever with the weight.
    RunsToInfinity,
    /// The maximiser is finite, but the profile interval is not bounded below the cap.
    UnboundedAbove {
        /// The cap that the interval reaches.
        cap: f64,
    },
}

/// A weight that these data do not identify, with a one-sentence explanation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Unidentified {
    /// Weight name.
    pub weight: String,
    /// The reason, machine-readable.
    #[serde(flatten)]
    pub reason: Reason,
    /// "B is not identified by these data: ...".
    pub message: String,
    /// The value at which the other weights and the log-likelihood were evaluated
    /// (`null` = infinity, the limit; 0 for a constant feature, which has no effect).
    pub value_used: Option<f64>,
    /// Lower end of the profile interval, when computed.
    pub lower: Option<f64>,
}

/// A profile-likelihood interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Interval {
    /// Lower end (0 when the bound is inside the interval).
    pub lower: f64,
    /// Upper end; `None` when unbounded above (see [`Reason::UnboundedAbove`]).
    pub upper: Option<f64>,
    /// Whether the interval is unbounded above.
    pub unbounded_above: bool,
}

/// One weight's result.
#[derive(Debug, Clone, PartialEq)]
pub struct WeightEstimate {
    /// Feature / weight name.
    pub name: String,
    /// The estimate; `None` when not identified.
    pub value: Option<f64>,
    /// The value used in the reported likelihood (infinite for a weight that runs to
    /// infinity).
    pub value_used: f64,
    /// Whether the estimate is exactly at the bound zero.
    pub at_bound: bool,
    /// Standard error from the observed information (weights inside their bounds only).
    pub std_err: Option<f64>,
    /// Profile-likelihood interval, when computed.
    pub interval: Option<Interval>,
    /// Why it is not identified, if it is not.
    pub unidentified: Option<Unidentified>,
    /// The bootstrap calibration of its interval, when asked for.
    pub bootstrap: Option<BootstrapInfo>,
}

/// The result of [`fit`].
#[derive(Debug, Clone)]
pub struct Estimate {
    /// One entry per weight, in feature order.
    pub weights: Vec<WeightEstimate>,
    /// Log-likelihood at the estimate (the supremum when a weight runs to infinity).
    pub loglik: f64,
    /// Samples used.
    pub samples: usize,
    /// Largest KKT residual at the answer (gradient units: log-likelihood per unit weight).
    pub kkt_residual: f64,
    /// Solver status.
    pub status: Status,
    /// Newton iterations.
    pub iterations: usize,
    /// Likelihood evaluations, including those of the profiles.
    pub evaluations: usize,
    /// Set when the information matrix could not be inverted; says why.
    pub std_err_note: Option<String>,
}

impl Estimate {
    /// The weight values used (infinite ones as `f64::INFINITY`).
    pub fn values_used(&self) -> Vec<f64> {
        self.weights.iter().map(|w| w.value_used).collect()
    }

    /// Names of the weights that are not identified.
    pub fn unidentified(&self) -> Vec<&Unidentified> {
        self.weights
            .iter()
            .filter_map(|w| w.unidentified.as_ref())
            .collect()
    }
}

/// Chi-square(1) quantile at `level`, by bisection on the normal CDF (`level` in (0, 1)).
pub fn chi2_1_quantile(level: f64) -> f64 {
    // chi2_1 quantile = z^2 with z the (1+level)/2 normal quantile.
    let p = 0.5 * (1.0 + level);
    let (mut lo, mut hi) = (0.0_f64, 40.0_f64);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if normal_cdf(mid) < p {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let z = 0.5 * (lo + hi);
    z * z
}

fn normal_cdf(x: f64) -> f64 {
    0.5 * erfc(-x / std::f64::consts::SQRT_2)
}

/// Complementary error function (W. J. Cody's rational approximations via erfc
/// continued fraction would be overkill here; this is Numerical Recipes' erfcc with
/// relative error below 1.2e-7, ample for a quantile refined by bisection).
fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let r = t
        * (-z * z - 1.26551223
            + t * (1.00002368
                + t * (0.37409196
                    + t * (0.09678418
                        + t * (-0.18628806
                            + t * (0.27886807
                                + t * (-1.13520398
                                    + t * (1.48851587 + t * (-0.82215223 + t * 0.17087277)))))))))
            .exp();
    if x >= 0.0 {
        r
    } else {
        2.0 - r
    }
}

/// Fits the weights of `data`. Progress of the main solve goes to `observer`.
pub fn fit<O: Observer + ?Sized>(
    data: &Dataset,
    opts: &FitOptions,
    observer: &mut O,
) -> Result<Estimate, FitError> {
    let k = data.dim();
    if data.is_empty() {
        return Err(FitError::TooFewSamples {
            source_name: "data".into(),
            what: "no samples to fit".into(),
        });
    }
    if !(opts.level > 0.0 && opts.level < 1.0) {
        return Err(FitError::Config {
            what: format!("confidence level {} is not in (0, 1)", opts.level),
        });
    }
    if !(opts.unbounded_scale.is_finite() && opts.unbounded_scale > 0.0) {
        return Err(FitError::Config {
            what: format!(
                "unbounded scale {} is not a positive number",
                opts.unbounded_scale
            ),
        });
    }
    if let Some(s) = &opts.start {
        if s.len() != k || s.iter().any(|v| !v.is_finite() || *v < 0.0) {
            return Err(FitError::Config {
                what: format!("start point needs {k} finite non-negative weights"),
            });
        }
    }
    let names = data.names().to_vec();
    let descs = data.descriptions().to_vec();
    let (stats, data_spreads) = data.feature_stats_and_spreads();
    let half_chi2 = 0.5 * chi2_1_quantile(opts.level);

    // 1. Constant features and weights whose optimum is at infinity.
    let mut constant: Vec<bool> = stats.iter().map(|s| s.max_spread == 0.0).collect();
    let mut infinite = vec![false; k];
    let mut work: std::borrow::Cow<'_, Dataset> = std::borrow::Cow::Borrowed(data);
    let mut work_stats = stats.clone();
    loop {
        let newly: Vec<usize> = (0..k)
            .filter(|&c| {
                !constant[c]
                    && !infinite[c]
                    && work_stats[c].max_spread > 0.0
                    && work_stats[c].asymptotic_slope == 0.0
            })
            .collect();
        if newly.is_empty() {
            break;
        }
        for &c in &newly {
            infinite[c] = true;
        }
        let all: Vec<usize> = (0..k).filter(|&c| infinite[c]).collect();
        work = std::borrow::Cow::Owned(data.restrict_to_ties(&all));
        work_stats = work.feature_stats();
    }
    // Features that only became constant in the limit problem are constant there too.
    let constant_in_limit: Vec<bool> = (0..k)
        .map(|c| !constant[c] && !infinite[c] && work_stats[c].max_spread == 0.0)
        .collect();
    for c in 0..k {
        if constant_in_limit[c] {
            constant[c] = true;
        }
    }

    let work_is_data = !infinite.iter().any(|&b| b);
    let fixed: Vec<bool> = (0..k).map(|c| constant[c] || infinite[c]).collect();
    let mut base_bounds = Bounds::nonnegative(k);
    for (c, _) in fixed.iter().enumerate().filter(|(_, f)| **f) {
        base_bounds.fix(c, 0.0);
    }
    let gtol: Vec<f64> = work_stats
        .iter()
        .map(|s| (opts.tol * s.total_spread).max(f64::MIN_POSITIVE))
        .collect();
    let solver = ProjectedNewton {
        gtol,
        max_iter: opts.max_iter,
        ..Default::default()
    };
    let mut evaluations_pre = 0;
    let caps: Vec<f64> = stats
        .iter()
        .map(|s| {
            if s.max_spread > 0.0 {
                opts.unbounded_scale / s.max_spread
            } else {
                f64::INFINITY
            }
        })
        .collect();

    if opts.cap_weights {
        let upper: Vec<f64> = (0..k)
            .map(|c| {
                if fixed[c] {
                    base_bounds.upper()[c]
                } else {
                    caps[c]
                }
            })
            .collect();
        base_bounds = Bounds::new(base_bounds.lower().to_vec(), upper).expect("caps are positive");
    }
    let reference_nll = opts.reference_loglik.map(|l| -l);
    let coarse = |evals: &mut usize| {
        let spreads = if work_is_data {
            data_spreads.clone()
        } else {
            work.spreads()
        };
        coarse_start(
            &work,
            &spreads,
            &base_bounds,
            &solver,
            &caps,
            opts.parallel,
            evals,
        )
    };
    let given_start = opts.start.is_some();
    let start = match &opts.start {
        Some(s) => s.clone(),
        None => coarse(&mut evaluations_pre),
    };

    let mut evaluations = evaluations_pre;
    let (sol, loglik) = if work.is_empty() {
        // Every sample is explained perfectly in the limit.
        let sol = Solution {
            x: vec![0.0; k],
            f: 0.0,
            gradient: vec![0.0; k],
            hessian: DMatrix::zeros(k, k),
            kkt: vec![0.0; k],
            kkt_residual: 0.0,
            iterations: 0,
            evaluations: 0,
            status: Status::Converged,
        };
        (sol, 0.0)
    } else {
        let nll = nll_of(&work, opts.parallel);
        let mut sol = solver.minimize(&nll, &base_bounds, &start, observer);
        evaluations += sol.evaluations;
        // A given start (e.g. the previous point of a profile) far from the answer can leave
        // the solver stuck where the likelihood is flat at its floor; an answer worse than the
        // uniform choice model (all weights 0) shows it. Start again from the coarse fit.
        if given_start && sol.f > work.uniform_nll() {
            let mut pre = 0;
            let x0 = coarse(&mut pre);
            sol = solver.minimize(&nll, &base_bounds, &x0, observer);
            evaluations += pre + sol.evaluations;
        }
        let f = sol.f;
        (sol, -f)
    };

    // 2. Standard errors over the weights strictly inside their bounds.
    let free: Vec<usize> = (0..k).filter(|&c| !fixed[c] && sol.x[c] > 0.0).collect();
    let (std_errs, std_err_note) = std_errors(&sol.hessian, &free, &names);

    // 3. Bootstrap calibration of the intervals, then the profile intervals.
    let boot = match (&opts.bootstrap, opts.intervals && !work.is_empty()) {
        (Some(b), true) => {
            let (info, evals) = bootstrap(
                &work,
                &sol,
                &base_bounds,
                &solver,
                &caps,
                b,
                opts.level,
                opts.parallel,
            )?;
            evaluations += evals;
            Some(info)
        }
        _ => None,
    };
    let mut weights = Vec::with_capacity(k);
    let mut cache = ProfileCtx {
        data: &work,
        stats: &work_stats,
        base: &base_bounds,
        solver: &solver,
        parallel: opts.parallel,
        evaluations: 0,
        dir: vec![0.0; k],
        reference: reference_nll,
    };
    for c in 0..k {
        let name = names[c].clone();
        let desc = &descs[c];
        if constant[c] {
            let why = if constant_in_limit[c] {
                let inf: Vec<&str> = (0..k)
                    .filter(|&j| infinite[j])
                    .map(|j| names[j].as_str())
                    .collect();
                format!(
                    "its feature ({desc}) does not vary across the controls that remain once {} goes to infinity",
                    inf.join(", ")
                )
            } else {
                format!("its feature ({desc}) never varies across the grid controls in any sample, so the likelihood does not depend on {name}")
            };
            weights.push(WeightEstimate {
                name: name.clone(),
                value: None,
                value_used: 0.0,
                at_bound: false,
                std_err: None,
                interval: None,
                bootstrap: None,
                unidentified: Some(Unidentified {
                    weight: name.clone(),
                    reason: Reason::Constant,
                    message: format!("{name} is not identified by these data: {why}"),
                    value_used: Some(0.0),
                    lower: None,
                }),
            });
            continue;
        }
        if infinite[c] {
            let mut lower = None;
            let mut interval = None;
            if opts.intervals {
                let others: Vec<usize> = (0..k).filter(|&j| infinite[j] && j != c).collect();
                let sub: std::borrow::Cow<'_, Dataset> = if others.is_empty() {
                    std::borrow::Cow::Borrowed(data)
                } else {
                    std::borrow::Cow::Owned(data.restrict_to_ties(&others))
                };
                let sub_stats = sub.feature_stats();
                let mut b = Bounds::nonnegative(k);
                for j in 0..k {
                    if (fixed[j] && j != c) || sub_stats[j].max_spread == 0.0 {
                        b.fix(j, 0.0);
                    }
                }
                let mut ctx = ProfileCtx {
                    data: &sub,
                    stats: &sub_stats,
                    base: &b,
                    solver: &solver,
                    parallel: opts.parallel,
                    evaluations: 0,
                    dir: vec![0.0; k],
                    reference: reference_nll,
                };
                let lo = ctx.lower_bound_decreasing(c, half_chi2, &sol.x, caps[c]);
                evaluations += ctx.evaluations;
                lower = Some(lo.min(caps[c]));
                interval = Some(Interval {
                    lower: lo,
                    upper: None,
                    unbounded_above: true,
                });
            }
            let lower_txt = lower
                .map(|l| format!("; the data only say {name} >= {} ({:.0} % profile likelihood, against the best value up to the cap {})", fmt_num(l), opts.level * 100.0, fmt_num(caps[c])))
                .unwrap_or_default();
            weights.push(WeightEstimate {
                name: name.clone(),
                value: None,
                value_used: f64::INFINITY,
                at_bound: false,
                std_err: None,
                interval,
                bootstrap: None,
                unidentified: Some(Unidentified {
                    weight: name.clone(),
                    reason: Reason::RunsToInfinity,
                    message: format!(
                        "{name} is not identified by these data: in every sample the observed control has the smallest value of its feature ({desc}) among the grid controls, so the likelihood keeps rising as {name} grows{lower_txt}"
                    ),
                    value_used: None,
                    lower,
                }),
            });
            continue;
        }
        let w = sol.x[c];
        let se = std_errs[c];
        let mut interval = None;
        let mut unidentified = None;
        let half_chi2 = boot
            .as_ref()
            .and_then(|b| b[c])
            .map_or(half_chi2, |b| 0.5 * b.critical);
        if opts.intervals {
            let iv = cache.interval(c, &sol, half_chi2, se, caps[c]);
            if iv.unbounded_above {
                unidentified = Some(Unidentified {
                    weight: name.clone(),
                    reason: Reason::UnboundedAbove { cap: caps[c] },
                    message: if w > caps[c] {
                        format!(
                            "{name} is not identified by these data: the maximum lies at {name} = {}, beyond the cap {} where the data stop telling values apart; against the best value up to the cap the {:.0} % profile likelihood only says {name} >= {}",
                            fmt_num(w),
                            fmt_num(caps[c]),
                            opts.level * 100.0,
                            fmt_num(iv.lower)
                        )
                    } else {
                        format!(
                            "{name} is not identified by these data: the log-likelihood stays within {:.2} of its maximum from {name} = {} up to the cap {name} = {} (the {:.0} % profile-likelihood interval is unbounded above)",
                            half_chi2,
                            fmt_num(iv.lower),
                            fmt_num(caps[c]),
                            opts.level * 100.0
                        )
                    },
                    value_used: Some(w),
                    lower: Some(iv.lower),
                });
            }
            interval = Some(iv);
        } else if w > caps[c] {
            unidentified = Some(Unidentified {
                weight: name.clone(),
                reason: Reason::UnboundedAbove { cap: caps[c] },
                message: format!(
                    "{name} is not identified by these data: the maximum lies at {name} = {}, beyond the cap {} where the data stop telling values apart",
                    fmt_num(w),
                    fmt_num(caps[c])
                ),
                value_used: Some(w),
                lower: None,
            });
        }
        let ok = unidentified.is_none();
        weights.push(WeightEstimate {
            name,
            value: ok.then_some(w),
            value_used: w,
            at_bound: w == 0.0,
            std_err: if ok { se } else { None },
            interval,
            unidentified,
            bootstrap: boot.as_ref().and_then(|b| b[c]),
        });
    }
    evaluations += cache.evaluations;
    Ok(Estimate {
        weights,
        loglik,
        samples: data.len(),
        kkt_residual: sol.kkt_residual,
        status: sol.status,
        iterations: sol.iterations,
        evaluations,
        std_err_note,
    })
}

/// The `q` quantile (`0 <= q <= 1`, nearest rank from above) of sorted values.
fn quantile_sorted(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let i = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1;
    v[i]
}

/// The conditional parametric bootstrap of [`Bootstrap`] on the (limit) data `data` with
/// answer `sol`: per weight not fixed by `bounds`, its calibration.
#[allow(clippy::too_many_arguments)]
fn bootstrap(
    data: &Dataset,
    sol: &Solution,
    bounds: &Bounds,
    solver: &ProjectedNewton,
    caps: &[f64],
    b: &Bootstrap,
    level: f64,
    parallel: bool,
) -> Result<(Vec<Option<BootstrapInfo>>, usize), FitError> {
    let k = data.dim();
    if b.replicates == 0 {
        return Err(FitError::Config {
            what: "a bootstrap needs at least one replicate".into(),
        });
    }
    let free: Vec<usize> = (0..k)
        .filter(|&c| bounds.lower()[c] < bounds.upper()[c])
        .collect();
    // The generating weights: the estimate, beyond the cap at the cap.
    let truth: Vec<f64> = (0..k)
        .map(|c| {
            if sol.x[c] > caps[c] {
                caps[c]
            } else {
                sol.x[c]
            }
        })
        .collect();
    // Each sample's fitted policy, once.
    let policies: Vec<riskfield_model::Policy> = (0..data.len())
        .map(|i| {
            let s = data.sample(i);
            let e: Vec<f64> = (0..s.controls())
                .map(|j| {
                    (0..k)
                        .filter(|&c| truth[c] != 0.0)
                        .map(|c| truth[c] * s.get(j, c))
                        .sum()
                })
                .collect();
            riskfield_model::Policy::from_energies(&e)
        })
        .collect();
    let mut lr: Vec<Vec<f64>> = vec![Vec::with_capacity(b.replicates); k];
    let mut est: Vec<Vec<f64>> = vec![Vec::with_capacity(b.replicates); k];
    let mut evaluations = 0;
    let chi2 = chi2_1_quantile(level);
    for r in 0..b.replicates {
        let mut sampler = riskfield_model::Sampler::new(b.seed.wrapping_add(r as u64));
        let obs: Vec<usize> = policies.iter().map(|p| sampler.sample(p)).collect();
        let rep = data.with_observed(&obs)?;
        let nll = nll_of(&rep, parallel);
        let full = solver.minimize(&nll, bounds, &truth, &mut ());
        evaluations += full.evaluations;
        for &c in &free {
            est[c].push(full.x[c]);
            let mut bc = bounds.clone();
            bc.fix(c, truth[c]);
            let mut x0 = full.x.clone();
            x0[c] = truth[c];
            let p = solver.minimize(&nll, &bc, &x0, &mut ());
            evaluations += p.evaluations;
            lr[c].push((2.0 * (p.f - full.f)).max(0.0));
        }
    }
    let mut out = vec![None; k];
    for &c in &free {
        lr[c].sort_by(f64::total_cmp);
        est[c].sort_by(f64::total_cmp);
        let q = quantile_sorted(&lr[c], level);
        let hi = quantile_sorted(&est[c], 0.5 * (1.0 + level));
        out[c] = Some(BootstrapInfo {
            lr_quantile: q,
            critical: q.max(chi2),
            percentile: (
                quantile_sorted(&est[c], 0.5 * (1.0 - level)),
                if hi > caps[c] { f64::INFINITY } else { hi },
            ),
            replicates: b.replicates,
        });
    }
    Ok((out, evaluations))
}

/// A starting point from a fit to a weighted subsample, so that the full-data Newton
/// iterations start close to the answer. The subsample keeps every sample that carries a
/// large share of some feature's variation across controls (for the obstacle kernel these
/// are the few samples near a tire, which a plain stride would miss) with weight 1, and
/// every 8th of the others with weight 8: an unbiased (Horvitz-Thompson) estimate of the
/// full log-likelihood. Of each sample's controls it keeps the observed one and a uniform
/// sample of about [`COARSE_CONTROLS`] others (every `s`-th): the conditional likelihood of
/// sampled alternatives, whose maximiser also estimates the full one. Together about a
/// fourteenth of the cost of a full evaluation. Zero for small data sets.
#[allow(clippy::too_many_arguments)]
fn coarse_start(
    data: &Dataset,
    spreads: &[f64],
    bounds: &Bounds,
    solver: &ProjectedNewton,
    caps: &[f64],
    parallel: bool,
    evals: &mut usize,
) -> Vec<f64> {
    let k = data.dim();
    let m = data.len();
    let mut x = vec![0.0; k];
    if m < 400 {
        return x;
    }
    const STRIDE: usize = 8;
    let mut keep = vec![false; m];
    let most = m / 16;
    let mut order: Vec<usize> = Vec::with_capacity(m);
    for c in 0..k {
        // The largest spreads holding half of this feature's total, at most m / 16 samples
        // (ties in sample order): the `most` largest, then those in order.
        let larger = |a: &usize, b: &usize| {
            spreads[*b * k + c]
                .total_cmp(&spreads[*a * k + c])
                .then(a.cmp(b))
        };
        order.clear();
        order.extend(0..m);
        if most < m {
            order.select_nth_unstable_by(most, larger);
        }
        order.truncate(most);
        order.sort_unstable_by(larger);
        let total: f64 = (0..m).map(|i| spreads[i * k + c]).sum();
        let mut acc = 0.0;
        for &i in &order {
            if acc >= 0.5 * total || spreads[i * k + c] <= 0.0 {
                break;
            }
            acc += spreads[i * k + c];
            keep[i] = true;
        }
    }
    let mut idx = Vec::new();
    let mut w = Vec::new();
    for (i, &kept) in keep.iter().enumerate() {
        if kept {
            idx.push(i);
            w.push(1.0);
        } else if i % STRIDE == 0 {
            idx.push(i);
            w.push(STRIDE as f64);
        }
    }
    let controls = idx.iter().map(|&i| data.controls(i)).max().unwrap_or(0);
    let sub = data.weighted_thinned_subset(&idx, &w, (controls / COARSE_CONTROLS).max(1));
    let nll = nll_of(&sub, parallel);
    let loose = ProjectedNewton {
        gtol: solver.gtol.iter().map(|g| g * 1e3).collect(),
        ftol: 1e-9,
        max_iter: 40,
        ..solver.clone()
    };
    let sol = loose.minimize(&nll, bounds, &x, &mut ());
    // In units of full-data evaluations.
    *evals += (sol.evaluations * sub.total_rows()).div_ceil(data.total_rows().max(1));
    for c in 0..k {
        let v = sol.x[c];
        x[c] = if v.is_finite() && v <= caps[c] {
            v
        } else {
            0.0
        };
    }
    x
}

/// Controls per sample that the coarse start keeps, about (besides the observed one).
const COARSE_CONTROLS: usize = 100;

/// Short number formatting for messages.
fn fmt_num(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if v.abs() >= 1e5 || v.abs() < 1e-3 {
        format!("{v:.3e}")
    } else {
        format!("{v:.4}")
    }
}

fn nll_of(data: &Dataset, parallel: bool) -> NegLogLik<'_> {
    if parallel {
        NegLogLik::new(data)
    } else {
        NegLogLik::sequential(data)
    }
}

/// Standard errors from the inverse of the Hessian block over `free`.
fn std_errors(
    h: &DMatrix<f64>,
    free: &[usize],
    names: &[String],
) -> (Vec<Option<f64>>, Option<String>) {
    let k = h.nrows();
    let mut out = vec![None; k];
    if free.is_empty() {
        return (out, None);
    }
    let n = free.len();
    let hff = DMatrix::from_fn(n, n, |a, b| h[(free[a], free[b])]);
    match hff.clone().cholesky() {
        Some(ch) => {
            let inv = ch.inverse();
            for (a, &c) in free.iter().enumerate() {
                let v = inv[(a, a)];
                if v.is_finite() && v > 0.0 {
                    out[c] = Some(v.sqrt());
                }
            }
            (out, None)
        }
        None => {
            let names: Vec<&str> = free.iter().map(|&c| names[c].as_str()).collect();
            (
                out,
                Some(format!(
                    "the observed information over {} is singular: these weights are not separately identified, so no standard errors",
                    names.join(", ")
                )),
            )
        }
    }
}

/// `dx / dt` along the profile of weight `c` at the optimum: `-H_FF^-1 H_Fc` over the
/// weights strictly inside their bounds, 0 elsewhere, 1 for `c`.
fn profile_tangent(h: &DMatrix<f64>, x: &[f64], base: &Bounds, c: usize) -> Vec<f64> {
    let k = x.len();
    let mut dir = vec![0.0; k];
    dir[c] = 1.0;
    let free: Vec<usize> = (0..k)
        .filter(|&j| j != c && x[j] > base.lower()[j] && base.lower()[j] < base.upper()[j])
        .collect();
    if free.is_empty() {
        return dir;
    }
    let n = free.len();
    let hff = DMatrix::from_fn(n, n, |a, b| h[(free[a], free[b])]);
    let rhs = nalgebra::DVector::from_fn(n, |a, _| -h[(free[a], c)]);
    if let Some(ch) = hff.cholesky() {
        let d = ch.solve(&rhs);
        for (a, &j) in free.iter().enumerate() {
            dir[j] = d[a];
        }
    }
    dir
}

/// Profile computations over one data set.
struct ProfileCtx<'a> {
    data: &'a Dataset,
    stats: &'a [FeatureStats],
    base: &'a Bounds,
    solver: &'a ProjectedNewton,
    parallel: bool,
    evaluations: usize,
    /// Tangent of the profile path `dx / dt` at the optimum (zero when unknown): inner
    /// solves start from its first-order prediction.
    dir: Vec<f64>,
    /// The negative log-likelihood to measure the intervals against, when it is below this
    /// fit's own minimum (see [`FitOptions::reference_loglik`]).
    reference: Option<f64>,
}

impl ProfileCtx<'_> {
    /// `p_c(t)`: the minimum NLL with weight `c` fixed at `t`; returns (value, slope, x).
    fn profile(&mut self, c: usize, t: f64, warm: &[f64]) -> (f64, f64, Vec<f64>) {
        let mut b = self.base.clone();
        b.fix(c, t);
        let nll = nll_of(self.data, self.parallel);
        let step = t - warm[c];
        let mut x0: Vec<f64> = warm
            .iter()
            .zip(&self.dir)
            .map(|(w, d)| w + step * d)
            .collect();
        x0[c] = t;
        // The solver projects the start onto the bounds; fall back to the plain warm start
        // if the prediction is not finite.
        if x0.iter().any(|v| !v.is_finite()) {
            x0 = warm.to_vec();
            x0[c] = t;
        }
        let sol = self.solver.minimize(&nll, &b, &x0, &mut ());
        self.evaluations += sol.evaluations;
        (sol.f, sol.gradient[c], sol.x)
    }

    /// `best` lowered to the reference, if there is one below it.
    fn against(&self, best: f64) -> f64 {
        self.reference.map_or(best, |r| r.min(best))
    }

    fn interval(
        &mut self,
        c: usize,
        sol: &Solution,
        half_chi2: f64,
        se: Option<f64>,
        cap: f64,
    ) -> Interval {
        let target = self.against(sol.f) + half_chi2;
        let w = sol.x[c];
        let slope_cap = self.stats[c].asymptotic_slope;
        let hcc = sol.hessian[(c, c)];
        let quad_step = se.unwrap_or_else(|| if hcc > 0.0 { 1.0 / hcc.sqrt() } else { 1.0 });
        self.dir = profile_tangent(&sol.hessian, &sol.x, self.base, c);
        let upper = self.upper_bound(c, sol, target, quad_step, cap, slope_cap);
        let lower = if w == 0.0 {
            // An estimate at 0 is inside its own interval.
            0.0
        } else if upper.is_none() && w > cap {
            // The maximum lies beyond the cap, where the data no longer tell values apart:
            // the likelihood ratio is measured against the best value up to the cap (the
            // parameter space is [0, cap]), so that the bound says what the data can say.
            let (pc, _, xc) = self.profile(c, cap, &sol.x);
            let target_cap = self.against(pc) + half_chi2;
            self.lower_bound(c, cap, &xc, target_cap, quad_step)
        } else {
            self.lower_bound(c, w, &sol.x, target, quad_step)
        };
        // Never above the estimate or the cap.
        let lower = lower.min(w).min(cap).max(0.0);
        Interval {
            lower,
            upper,
            unbounded_above: upper.is_none(),
        }
    }

    /// Root of `p(t) = target` above the optimum, or `None` when `p` stays below target up
    /// to `cap`.
    fn upper_bound(
        &mut self,
        c: usize,
        sol: &Solution,
        target: f64,
        quad_step: f64,
        cap: f64,
        slope_cap: f64,
    ) -> Option<f64> {
        let w = sol.x[c];
        if w >= cap {
            return None;
        }
        let mut lo = w;
        let mut hi = f64::INFINITY;
        let mut warm = sol.x.clone();
        let mut t = (w + 2.0 * quad_step.max(1e-12 * (1.0 + w))).min(cap);
        for _ in 0..100 {
            let (p, d, x) = self.profile(c, t, &warm);
            let h = p - target;
            if h.abs() <= 1e-7 * (1.0 + target.abs()).min(1e3) {
                return Some(t);
            }
            if h > 0.0 {
                hi = t;
            } else {
                lo = t;
                warm = x;
                if t >= cap {
                    return None;
                }
                // The profile's slope never exceeds the asymptotic slope, so it cannot
                // reach the target before this point.
                if slope_cap.is_finite() && p + slope_cap * (cap - t) < target {
                    return None;
                }
            }
            if hi.is_finite() && hi - lo <= 1e-9 * hi {
                return Some(0.5 * (lo + hi));
            }
            let newton = if d > 0.0 { t - h / d } else { f64::NAN };
            t = if hi.is_finite() {
                if newton > lo && newton < hi {
                    newton
                } else {
                    0.5 * (lo + hi)
                }
            } else if newton > t {
                newton.min(cap).max(t * 1.0001)
            } else {
                (2.0 * t).min(cap)
            };
            if !hi.is_finite() {
                t = t.min(cap);
            }
        }
        if hi.is_finite() {
            Some(hi)
        } else {
            None
        }
    }

    /// Root of `p(t) = target` below the optimum `w > 0`, or 0 when `p(0) <= target`.
    fn lower_bound(&mut self, c: usize, w: f64, warm: &[f64], target: f64, quad_step: f64) -> f64 {
        let mut lo = 0.0;
        let mut hi = w;
        let mut t = w - 2.0 * quad_step;
        if t <= 0.0 {
            t = 0.0;
        }
        for _ in 0..100 {
            let (p, d, _) = self.profile(c, t, warm);
            let h = p - target;
            if t == 0.0 && h <= 0.0 {
                return 0.0;
            }
            if h.abs() <= 1e-7 * (1.0 + target.abs()).min(1e3) {
                return t;
            }
            if h > 0.0 {
                lo = t;
            } else {
                hi = t;
            }
            if hi - lo <= 1e-9 * hi.max(f64::MIN_POSITIVE) {
                return 0.5 * (lo + hi);
            }
            let newton = if d < 0.0 { t - h / d } else { f64::NAN };
            t = if newton > lo && newton < hi {
                newton
            } else if lo == 0.0 && h <= 0.0 {
                0.0
            } else {
                0.5 * (lo + hi)
            };
            if t == 0.0 && lo == 0.0 && h > 0.0 {
                t = 0.5 * hi;
            }
        }
        0.5 * (lo + hi)
    }

    /// For a weight with no finite maximiser: the smallest `t` with `p(t) <= target`
    /// (`p` decreases to its limit as `t` grows).
    fn lower_bound_decreasing(&mut self, c: usize, half: f64, start: &[f64], cap: f64) -> f64 {
        let mut warm = start.to_vec();
        for (j, v) in warm.iter_mut().enumerate() {
            if !v.is_finite() || self.base.lower()[j] == self.base.upper()[j] && j != c {
                *v = self.base.lower()[j];
            }
        }
        // Measured against the best value up to the cap (values beyond it are not told
        // apart), so the bound never exceeds the cap.
        let (pc, _, _) = self.profile(c, cap, &warm);
        let target = self.against(pc) + half;
        let (p0, _, x0) = self.profile(c, 0.0, &warm);
        if p0 <= target {
            return 0.0;
        }
        warm = x0;
        let mut lo = 0.0;
        let mut t = cap.clamp(1e-12, 1.0);
        let mut hi = f64::INFINITY;
        for _ in 0..200 {
            let (p, d, x) = self.profile(c, t, &warm);
            let h = p - target;
            if h.abs() <= 1e-7 * (1.0 + target.abs()).min(1e3) {
                return t;
            }
            if h > 0.0 {
                lo = t;
                warm = x;
            } else {
                hi = t;
            }
            if hi.is_finite() && hi - lo <= 1e-9 * hi {
                return 0.5 * (lo + hi);
            }
            let newton = if d < 0.0 { t - h / d } else { f64::NAN };
            t = if hi.is_finite() {
                if newton > lo && newton < hi {
                    newton
                } else {
                    0.5 * (lo + hi)
                }
            } else if newton > t {
                newton.min(t * 1e3)
            } else {
                t * 10.0
            };
            if !t.is_finite() || t > 1e300 {
                return lo.min(cap);
            }
        }
        (if hi.is_finite() { hi } else { lo }).min(cap)
    }
}

/// An observer that records `(iteration, f, kkt_residual)` per iteration, for tests and
/// verbose command-line output.
#[derive(Debug, Default, Clone)]
pub struct Trace {
    /// Recorded iterations.
    pub rows: Vec<(usize, f64, f64)>,
}

impl Observer for Trace {
    fn observe(&mut self, s: &IterState<'_>) {
        self.rows.push((s.iter, s.f, s.kkt_residual));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::problem::Cost;
    use proptest::prelude::*;

    fn dataset(k: usize, m: usize, n: usize, vals: &[f64], obs: &[usize]) -> Dataset {
        let mut d = Dataset::new((0..k).map(|c| format!("w{c}")));
        for i in 0..m {
            d.push(&vals[i * n * k..(i + 1) * n * k], obs[i] % n)
                .unwrap();
        }
        d
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]
        /// On any data the answer is a KKT point of the convex problem, and no feasible point
        /// has a higher likelihood (global optimality), unless a weight is not identified.
        #[test]
        fn answer_is_a_global_kkt_point(
            vals in proptest::collection::vec(0.0f64..3.0, 3 * 20 * 6),
            obs in proptest::collection::vec(0usize..6, 20),
            probe in proptest::collection::vec(0.0f64..5.0, 3),
        ) {
            let d = dataset(3, 20, 6, &vals, &obs);
            let est = fit(&d, &FitOptions { intervals: false, ..Default::default() }, &mut ()).unwrap();
            let nll = NegLogLik::new(&d);
            let x = est.values_used();
            if x.iter().all(|v| v.is_finite()) {
                let stats = d.feature_stats();
                let mut g = vec![0.0; 3];
                crate::problem::Gradient::gradient(&nll, &x, &mut g);
                for c in 0..3 {
                    let tol = 1e-6 * (1.0 + stats[c].total_spread);
                    if x[c] > 0.0 {
                        prop_assert!(g[c].abs() <= tol, "free weight {} gradient {}", c, g[c]);
                    } else {
                        prop_assert!(g[c] >= -tol, "bound weight {} gradient {}", c, g[c]);
                    }
                }
            }
            prop_assert!(-est.loglik <= nll.cost(&probe) + 1e-9, "{} > {}", -est.loglik, nll.cost(&probe));
        }
    }

    #[test]
    fn chi2_quantile() {
        assert!((chi2_1_quantile(0.95) - 3.841458820694124).abs() < 1e-5);
        assert!((chi2_1_quantile(0.99) - 6.634896601021214).abs() < 1e-5);
    }
}
