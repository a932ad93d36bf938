//! The paper's night-course driving task as a SUMO scenario, and courses from any SUMO
//! network.
//!
//! The paper ("Mathematical Models of Human Drivers Using Artificial Risk Fields",
//! section *Driving Task*) drives a 4.8 km two-lane city highway at night with four tires
//! (d_o = 0.3 m) in the driver's lane, each hidden behind a curve. This crate
//!
//! - lays that course out ([`design::CourseDesign::night_course`]: straights, circular
//!   curves, edges of at most 300 m, tires on the right lane's centre after curves) and
//!   writes it as SUMO plain XML plus routes, drawings and a `.sumocfg`
//!   ([`generate::write_scenario`]), deterministically;
//! - reads SUMO networks with a streaming quick-xml reader ([`net::Network`]: edges,
//!   lanes with shapes, internal lanes, connections) and chains a route's lane centre
//!   lines through the junctions ([`net::Network::route_centerline`]);
//! - reads route and additional files for routes and stopped vehicles, the obstacles
//!   ([`routes::RouteSet`]), and `.sumocfg` file lists ([`routes::SumoConfig`]);
//! - exports the course (the centre line C and obstacle list O of the paper's risk
//!   terms) as the model crate's course file ([`export::ExportRequest`], giving a
//!   `riskfield_model::course::CourseFile`).
//!
//! - reads CommonRoad scenarios (XML 2018b and 2020a: lanelets, recorded vehicles, static
//!   obstacles; [`commonroad::read`]) and makes each recorded vehicle a course, a driving
//!   log and road users ([`real`]); reads NGSIM trajectory CSV as such a scenario of
//!   straight lanes ([`ngsim::read`]).
//!
//! - writes a CommonRoad scene as a SUMO scenario folder: a network with one lane per
//!   lanelet for netconvert, the recorded vehicles as routes and a replay file ([`import`]).
//!
//! Every fault in a file is a [`ScenarioError`] naming the file and, for XML, the line.
//!
//! User guide: `docs/src/night-course.md` and `docs/src/sumo.md` in the repository (an mdBook: `mdbook build docs`).
#![deny(missing_docs)]

pub mod commonroad;
pub mod design;
pub mod error;
pub mod export;
pub mod generate;
pub mod geometry;
mod guard;
pub mod import;
pub mod net;
pub mod ngsim;
pub mod real;
pub mod routes;
mod xml;

pub use design::CourseDesign;
pub use error::{Result, ScenarioError};
pub use export::ExportRequest;
pub use geometry::{Point, Polyline};
pub use net::Network;
pub use riskfield_model::course::CourseFile;
pub use routes::{RouteSet, SumoConfig};
