//! # riskfield-fit
//!
//! Maximum-likelihood fitting of the risk-field driver model (section "Model Fitting" of
//! "Mathematical Models of Human Drivers Using Artificial Risk Fields").
//!
//! For additive risk and cost (Eq. risk-model-form) the log-likelihood of observed
//! (state, control) pairs (Eq. concave) is concave in the weights at a fixed preview time
//! (Theorem 1), so the fit is a convex problem with a global optimum. The crate keeps the
//! pieces apart, as argmin does:
//!
//! - [`dataset`]: [`Dataset`], M samples of an `n x K` feature matrix and the observed
//!   control, centered on the observed row.
//! - [`problem`]: the objective traits ([`Cost`], [`Gradient`], [`Hessian`],
//!   [`SecondOrder`]) and [`NegLogLik`], the negative log-likelihood with its analytic
//!   gradient and Hessian, evaluated in one fused pass (in parallel with rayon).
//! - [`solver`]: [`ProjectedNewton`], a bound-constrained Newton method with an active set
//!   that handles `w >= 0` exactly and stops on a KKT test; progress goes to an
//!   [`Observer`]. It knows nothing of driving.
//! - [`estimate`]: [`fit`], which detects weights the data cannot identify (a feature that
//!   never varies, a weight whose optimum is at infinity, a profile interval unbounded
//!   above), then reports standard errors from the observed information and
//!   profile-likelihood intervals.
//! - [`profile1d`]: maximising a profile likelihood over one scalar (preview time
//!   `delta_p`, obstacle kernel width `d_o`) on a grid or by bracketed golden-section search.
//! - [`driving`]: from driving logs to a [`Dataset`] with the model's features
//!   ([`riskfield_model::RiskField`]); deriving `u1, u2` from the states when a log lacks
//!   them; segmentation by obstacle encounter.
//! - [`fcd`]: reading SUMO FCD output as a driving log of one vehicle.
//! - [`source`]: the data of one fit, from a log or FCD, with the road users (what
//!   `riskfield fit` and the Python package's `riskfield.fit` read).
//! - [`trial`]: [`trial::fit_trial`], preview selection, width profile and the final fit of one
//!   trial or segment; with a preview search (continuous, or a grid of several values), the
//!   preview's own interval and the weights' joint (weight, preview) intervals
//!   ([`trial::PreviewUncertainty`]).
//!   [`trial::fit_trial_pooled`] fits one set of weights to a pool of groups of samples, each
//!   group under its own field and road users ([`driving::Group`]): a population of recorded
//!   vehicles, or one vehicle with one course per lane; one group is exactly
//!   [`trial::fit_trial_among`].
//! - [`report`]: the `fit.json` format and parameter quantile tables (Table 1).
//!
//! ## Fitting `path` drivers
//!
//! A `path` field ([`riskfield_model::RiskField::path`]) has six features, weights `A..F`
//! ([`riskfield_model::RiskKind::weight_names`]); `F` weighs the road-user term. Its data
//! come with the road users recorded around the fitted vehicle ([`driving::RoadUsers`]: a
//! [`riskfield_model::Traffic`] and the id of the vehicle's own track to skip):
//! [`driving::build_dataset_among`] takes each sample's features with
//! `field.features_in(state, traffic.scene_at(t))`, and [`trial::fit_trial_among`] also
//! chooses the term's time gap `tau` by profile likelihood ([`profile1d::Search`]: fixed,
//! grid or continuous), after the preview time and before the kernel width
//! ([`trial::TimeGapChoice`], `"time_gap"` and `"time_gap_profile"` in `fit.json`). Without
//! road users (`None`) the numbers are exactly [`driving::build_dataset`]'s and
//! [`trial::fit_trial`]'s; under `paper` nothing changes. From SUMO FCD, every other moving
//! vehicle of the file is a road user ([`fcd::road_users_from_fcd`], sizes from the
//! scenario's vTypes, else SUMO's default 5 m x 1.8 m).
//!
//! Measured (`tests/path_fit.rs`): 1200 samples of a driver with A..F = 0.544, 50, 0.05,
//! 1.416, 40.782, 5 behind a 10 m/s leader, fitted at the true tau = 1 s, give F = 5.40 +-
//! 0.34, A = 0.566 +- 0.057, D = 1.320 +- 0.074, E = 43.7 +- 3.4 (B not identified: no
//! obstacles). Behind a leader of varying speed the tau grid 0.4..2.0 s peaks at the true
//! 1.0 s; at a constant leader speed F and tau nearly trade off (`F (s0 + v tau)^2`), and
//! tau is weakly identified.
//!
//! User guide: `docs/src/fitting.md` in the repository (an mdBook: `mdbook build docs`).
#![deny(missing_docs)]

pub mod dataset;
pub mod driving;
pub mod error;
pub mod estimate;
pub mod fcd;
pub mod problem;
pub mod profile1d;
pub mod report;
pub mod smooth;
pub mod solver;
pub mod source;
pub mod store;
pub mod trial;

pub use dataset::{Dataset, FeatureStats, SampleView};
pub use error::FitError;
pub use estimate::{
    fit, Bootstrap, BootstrapInfo, Estimate, FitOptions, Interval, Reason, Trace, Unidentified,
    WeightEstimate,
};
pub use problem::{Cost, Gradient, Hessian, NegLogLik, SecondOrder};
pub use solver::{Bounds, IterState, Observer, ProjectedNewton, Solution, Status};
