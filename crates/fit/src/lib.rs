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
//! - [`trial`]: [`trial::fit_trial`], preview selection, width profile and the final fit of one
//!   trial or segment.
//! - [`report`]: the `fit.json` format and parameter quantile tables (Table 1).
#![deny(missing_docs)]

pub mod dataset;
pub mod driving;
pub mod error;
pub mod estimate;
pub mod fcd;
pub mod problem;
pub mod profile1d;
pub mod report;
pub mod solver;
pub mod trial;

pub use dataset::{Dataset, FeatureStats, SampleView};
pub use error::FitError;
pub use estimate::{fit, Estimate, FitOptions, Interval, Reason, Trace, Unidentified, WeightEstimate};
pub use problem::{Cost, Gradient, Hessian, NegLogLik, SecondOrder};
pub use solver::{Bounds, IterState, Observer, ProjectedNewton, Solution, Status};
