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

/// The largest driver result file a batch reads back (bytes): one is a few kB.
pub const MAX_RESULT: u64 = 16 << 20;

/// A refusal of [`riskfield_model::guard::read_text`] as an error naming `path` (and the line
/// of a NUL byte, of text that is not UTF-8, or where the file grew past its cap).
pub(crate) fn text_err(path: &std::path::Path, e: riskfield_model::guard::TextError) -> CosimError {
    use riskfield_model::guard::TextError;
    match e {
        TextError::Io(e) => io_err(path, e),
        TextError::At { line, message, .. } => CosimError::Parse {
            path: path.to_owned(),
            line,
            message,
        },
    }
}

/// The text file at `path`, read through the input guard, at most `max_bytes` of it.
pub(crate) fn read_text_file(path: &std::path::Path, max_bytes: u64) -> Result<String, CosimError> {
    riskfield_model::guard::read_text(path, max_bytes).map_err(|e| text_err(path, e))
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

#[cfg(test)]
mod guarded_files {
    use std::path::Path;

    /// A file that starts as JSON and has NUL bytes from line 3 on (`/dev/zero` copied in).
    fn with_nul(path: &Path) {
        let mut b = b"{\n  \"a\": 1,\n".to_vec();
        b.extend([0u8; 4096]);
        std::fs::write(path, b).unwrap();
    }

    #[test]
    fn the_batch_files_are_read_through_the_guard() {
        let d = tempfile::tempdir().unwrap();
        let nul = |name: &str| {
            let p = d.path().join(name);
            with_nul(&p);
            p
        };
        let p = nul("road.json");
        let e = crate::RoadProfile::load(&p).unwrap_err().to_string();
        assert_eq!(
            e,
            format!(
                "road profile {}:3: a NUL byte: not a text file",
                p.display()
            )
        );
        let p = nul("job.json");
        let e = crate::batch::Job::read(&p).unwrap_err().to_string();
        assert_eq!(e, format!("{}:3: a NUL byte: not a text file", p.display()));
        let p = nul("plan.json");
        let e = crate::shard::read_plan(&p).unwrap_err().to_string();
        assert_eq!(
            e,
            format!("{}:3: a NUL byte: not a text file (column 1)", p.display())
        );
        // A plan is streamed without a cap on its size, but a line may not grow without end.
        std::fs::write(&p, vec![b' '; 3 << 20]).unwrap();
        let e = crate::shard::read_plan(&p).unwrap_err().to_string();
        assert!(
            e.starts_with(&format!(
                "{}:1: a line longer than 1048576 bytes",
                p.display()
            )),
            "{e}"
        );
        assert_eq!(e.lines().count(), 1);
        with_nul(&d.path().join(crate::shard::SHARD_FILE));
        let e = crate::shard::ShardManifest::read(d.path())
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            format!(
                "{}:3: a NUL byte: not a text file",
                d.path().join(crate::shard::SHARD_FILE).display()
            )
        );
    }
}
