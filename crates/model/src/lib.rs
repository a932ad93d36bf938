//! # riskfield-model
//!
//! The human-driver model of "Mathematical Models of Human Drivers Using Artificial Risk
//! Fields" (Jensen et al.): a driver is a stochastic controller that scores every control of a
//! finite grid by the risk of the state it would reach after a preview time plus the control's
//! cost, and picks a control with probability proportional to `exp(-(risk + cost))`.
//!
//! - [`dynamics`]: the unicycle `(x, y, v, psi)` of Eq. (unicycle-model), propagated in closed
//!   form ([`propagate`]).
//! - [`grid`]: the control set `U` ([`ControlGrid`], 21 x 21 = 441 controls by default).
//! - [`course`]: centre line and obstacles with a spatial index ([`Course`], the paper's
//!   `ptLineDistance` and `obstacleDistance`), and the course file format ([`CourseFile`]).
//! - [`params`]: the weights A..E ([`RiskParams`]).
//! - [`features`]: the additive features of Eqs. (vehicle-model-risk) and
//!   (vehicle-control-cost) for every control ([`RiskField`], [`FeatureMatrix`]).
//! - [`policy`]: `P(u | x)` of Eq. (operator-choice-distribution) by log-sum-exp ([`Policy`],
//!   [`Model`]).
//! - [`sampler`]: Algorithm 1 with a seeded, stable RNG ([`Sampler`], [`simulate`]).
//! - [`log`]: the driving-log CSV format ([`read_log`], [`write_log`]).
//! - [`path`]: the `path` risk model beside the paper's ([`PathRisk`], [`RiskKind`]): risks
//!   along the previewed path, obstacles with their own sizes, road users (weight F).
//! - [`lanes`]: lane choice, the tactical layer of a `path` driver on a road of several
//!   lanes ([`LaneChoice`], [`Road`]): a softmax over keep / left / right with MOBIL's safety
//!   criterion.
//! - [`reflex`]: the emergency-braking reflex of a `path` driver, after its decision, for what
//!   the grid's comfortable braking can no longer stop in time ([`Reflex`]).
//! - [`scene`]: road users and obstacles of one decision ([`Scene`]) and recorded road users
//!   over time ([`Traffic`], the `--others` CSV).
//!
//! The user guide (`docs/src/model.md` in the repository, built with `mdbook build docs`)
//! describes the model as built and where it departs from the paper.
//!
//! # Example
//!
//! The paper's median driver on a straight 200 m lane with a tire: the distribution over the
//! 441 controls at one state, then a 10 s trajectory drawn with a fixed seed.
//!
//! ```
//! use riskfield_model::{simulate, ControlGrid, Course, CourseFile, Model, ObstacleTerm, RiskField, State, Weights};
//! use std::sync::Arc;
//!
//! let course = Course::new(CourseFile {
//!     centerline: vec![[0.0, 0.0], [200.0, 0.0]],
//!     obstacles: vec![[120.0, 0.0]],
//!     obstacle_diameter: 0.3,
//!     target_speed: 20.0,
//!     lane_width: 3.0,
//! })?;
//! let field = RiskField::new(Arc::new(course), ControlGrid::paper_default(), 1.2, ObstacleTerm::Paper)?;
//! let model = Model::from_field(field, Weights::new(vec![0.544, 16.349, 0.0, 1.416, 40.782])?)?;
//!
//! let start = State::new(0.0, 0.0, 20.0, 0.0);
//! let policy = model.policy(&start);
//! assert_eq!(policy.probs().len(), 441);
//! assert!((policy.probs().iter().sum::<f64>() - 1.0).abs() < 1e-9);
//!
//! let log = simulate(&model, start, 0.1, 100, 7);
//! assert_eq!(log.len(), 101);
//! assert_eq!(log, simulate(&model, start, 0.1, 100, 7)); // same seed, same trajectory
//! # Ok::<(), riskfield_model::ModelError>(())
//! ```
#![deny(missing_docs)]

pub mod course;
pub mod dynamics;
pub mod error;
pub mod fastmath;
pub mod features;
pub mod grid;
pub mod guard;
pub mod json;
pub mod lanes;
pub mod log;
pub mod params;
pub mod path;
pub mod policy;
pub mod reflex;
pub mod sampler;
pub mod scene;

pub use course::{Course, CourseFile, Nearest};
pub use dynamics::{propagate, Control, State};
pub use error::{ModelError, Result};
pub use features::{
    ExtraFeature, FeatureInput, FeatureMatrix, ObstacleTerm, RiskField, RiskKind, Scratch,
    FEATURE_NAMES, PAPER_FEATURES,
};
pub use grid::{Axis, ControlGrid};
pub use lanes::{
    LaneCar, LaneChange, LaneChoice, LaneOption, LanePlace, LaneState, Road, LANE_FEATURES,
    LANE_FEATURE_NAMES, LATERAL_RATE,
};
pub use log::{read_log, read_log_from, write_log, LogRow};
pub use params::{RiskParams, PARAM_NAMES};
pub use path::{PathRisk, PATH_FEATURES, PATH_FEATURE_NAMES};
pub use policy::{Model, Policy, Weights, Workspace};
pub use reflex::{Reaction, Reflex};
pub use sampler::{simulate, simulate_among, Sampler};
pub use scene::{Body, Scene, Track, Traffic};

/// The start state the command line uses by default: the first centre-line point, heading
/// along the first segment, at the target speed.
pub fn default_start(course: &Course) -> State {
    let ([x, y], psi) = course.point_at(0.0);
    State::new(x, y, course.target_speed(), psi)
}
