//! # riskfield-cosim
//!
//! Risk-field egos driving in a traffic simulation (SUMO), measured the same way as SUMO's own
//! drivers.
//!
//! - [`sim`]: the [`TrafficSim`] trait the loop is written against (start, step, bulk reads of
//!   watched vehicles, exact placement, collisions, close). `riskfield-bridge` implements it
//!   over libsumo; nothing here knows Python.
//! - [`convert`]: the model's car centre and math heading vs SUMO's front bumper and compass
//!   angle.
//! - [`run`]: the loop ([`run_riskfield`] of a [`RunSpec`]): every step each ego samples a control from the
//!   paper's Eq. (operator-choice-distribution) at its exact model state (rayon across egos),
//!   propagates the unicycle of Eq. (unicycle-model) by one step and is placed there; and
//!   [`run_builtin`] for Krauss, IDM and SL2015 on the same course.
//! - [`geometry`], [`metrics`]: footprint, collisions (SUMO's and geometric), lane and road
//!   departures, clearances, lateral offset, speed error, time to finish ([`DriverMetrics`]).
//! - [`perception`]: every vehicle of the live simulation near an ego, as the `path`
//!   model's road users and obstacles (one bulk read per step, a grid index in Rust).
//! - [`catalog`]: the route and vType ids (and vType sizes) a scenario defines, checked
//!   before any run.
//! - [`statistic`]: SUMO's statistic output, read with quick-xml.
//! - [`ssm`]: SUMO's SSM device output (minimum TTC, maximum DRAC per vehicle), read with
//!   quick-xml.
//! - [`batch`]: many drivers, one SUMO process per run (the binary re-launches itself as a
//!   worker), atomic per-driver results, resume, summaries independent of `--jobs`.
//! - [`shard`]: a plan split into shards `K/N` by SUMO run, and the merge of the shards'
//!   results into the summary an unsharded batch writes.
//! - [`replay`]: closed-loop log replay: one recorded vehicle driven by SUMO's own model among
//!   the others placed each step as recorded, episode after episode in one simulation.
//! - [`population`]: driver populations, including the `paper` distribution that reproduces
//!   Table 1's 5 / 50 / 95 % quantiles.
//!
//! User guide: `docs/src/sumo.md` in the repository (an mdBook: `mdbook build docs`).
#![deny(missing_docs)]

pub mod batch;
pub mod catalog;
pub mod convert;
pub mod geometry;
pub mod intervals;
pub mod metrics;
pub mod perception;
pub mod population;
pub mod replay;
pub mod road;
pub mod run;
pub mod setup;
pub mod shard;
pub mod share;
pub mod sim;
pub mod ssm;
pub mod statistic;
#[cfg(test)]
mod testing;
mod xml;

pub use metrics::{CollisionCounts, DriverMetrics, Impact, ImpactCounts, MetricsTracker};
pub use perception::PerceptionMode;
pub use road::RoadProfile;
pub use run::{run_builtin, run_riskfield, BuiltinModel, RunOutput, RunSpec, RunTiming};
pub use setup::{
    CarSize, Depart, DriverModel, DriverSpec, EgoSetup, Finish, ObstacleChoice, PerceptionSetup,
    RoadExtent, SumoSetup,
};
pub use sim::{
    CollisionEvent, DrivenStart, InsideTimes, Placement, ReplayPose, Reported, SimError,
    TrafficSim, TrafficVehicle, VehicleSpec,
};
pub use ssm::{read_ssm, SsmMeasures};
pub use statistic::SumoStatistics;

use std::path::PathBuf;
use thiserror::Error;

/// Errors of the co-simulation crate.
#[derive(Debug, Error)]
pub enum CosimError {
    /// The traffic simulation failed.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// A file could not be read or written.
    #[error("{}: {message}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// A file could not be parsed.
    #[error("{}:{line}: {message}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// What was wrong.
        message: String,
    },
    /// A driver could not be built (bad parameters).
    #[error("driver {id}: {message}")]
    Driver {
        /// Driver id.
        id: String,
        /// What was wrong.
        message: String,
    },
    /// Invalid settings.
    #[error("{0}")]
    Invalid(String),
}

pub(crate) fn io_err(path: &std::path::Path, e: std::io::Error) -> CosimError {
    CosimError::Io {
        path: path.to_owned(),
        message: e.to_string(),
    }
}

/// A value from a user's file as echoed in a message: at most 40 characters, the rest elided
/// with its length (a 10-million-digit number once came back whole).
pub fn cap(s: &str) -> String {
    const MAX: usize = 40;
    let n = s.chars().count();
    if n <= MAX {
        s.to_string()
    } else {
        format!(
            "{}... ({n} characters)",
            s.chars().take(MAX).collect::<String>()
        )
    }
}
