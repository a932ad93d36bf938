//! # riskfield-study
//!
//! The study of "Mathematical Models of Human Drivers Using Artificial Risk Fields", run on
//! trials we can make (the model's own sampler, or SUMO through the co-simulation) and on
//! any driving logs a user brings, through one code path.
//!
//! - [`trials`]: whole-course driving logs from drivers drawn from a parameter
//!   distribution ([`trials::generate_model_trials`], Algorithm 1 with decisions every
//!   `decision_dt` seconds, recorded at 60 Hz with documented Gaussian measurement noise),
//!   resampling and noise for logs from other sources ([`trials::record`]), the trial
//!   manifest (`trials.json`) and the collision check that decides which trials the
//!   evaluation keeps.
//! - [`protocol`]: the paper's section "Evaluating Driver Models": fit on the first two
//!   obstacle segments (best preview time of the paper's grid), sample 100 trajectories from
//!   the first held-out state, take the median `x, y` at each time and measure its distance to
//!   the held-out trajectory's polyline at 1, 2, 5, 10, 20 s, plus the absolute speed error;
//!   the same for a constant-speed, constant-turn-rate baseline ([`protocol::evaluate_trial`]).
//! - [`table`]: the min / median / max layout of the paper's Table 2 and the velocity errors
//!   ([`table::Table2`]).
//! - [`characterize`]: the section "Characterizing Driver Behavior": 20 trajectories around the
//!   first obstacle at the median parameters and at the 5th / 95th percentile of each of A, B,
//!   D, E, with the numbers that test each of the paper's claims ([`characterize::sweep`]).
//! - [`segments`]: Table 1, fits of every obstacle segment of every trial.
//! - [`figures`]: the figures (PNG and SVG) drawn with `riskfield-plot`.
//! - [`report`]: the `report.md` writer.
//! - [`path_study`]: the `path` section: tire contacts of `human` against `paper` drivers, B
//!   and F at their percentiles, following a leader.
//! - [`real`]: real human drivers: risk fields fitted to the recorded vehicles of CommonRoad
//!   (NGSIM-derived) scenarios, one course per lane segment, the other vehicles as road
//!   users; predictions from each vehicle's first state against a constant-speed,
//!   constant-turn-rate baseline ([`real::evaluate`]).
//! - [`realism`]: closed-loop log replay of CommonRoad scenes and WOSAC-style realism metrics
//!   (feature likelihoods under the rollouts, ADE/FDE, rates per vehicle-km, bootstrap summary).
//! - [`traffic`]: the traffic section's tables (lane changes, overtakes, SDLP, standstill,
//!   collisions by kind and by who caused them, per model).
//! - [`calibrate`]: B and F of the `human` population, against the paper's tire contacts and
//!   human car-following time gaps.
//!
//! User guide: `docs/src/study.md` in the repository (an mdBook: `mdbook build docs`).
#![deny(missing_docs)]

pub mod calibrate;
pub mod characterize;
pub mod figures;
pub mod path_study;
pub mod protocol;
pub mod real;
pub mod realism;
pub mod report;
pub mod segments;
pub mod table;
pub mod traffic;
pub mod trials;

use std::path::PathBuf;

/// Errors of the study. Each is one sentence naming what was wrong and where.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    /// An error from the model crate (course, log, parameters), with its file and line.
    #[error(transparent)]
    Model(#[from] riskfield_model::ModelError),
    /// An error from fitting.
    #[error(transparent)]
    Fit(#[from] riskfield_fit::FitError),
    /// An error from the co-simulation crate (population files).
    #[error(transparent)]
    Cosim(#[from] riskfield_cosim::CosimError),
    /// An error from the scenario crate (CommonRoad files), with its file, line and column.
    #[error(transparent)]
    Scenario(#[from] riskfield_scenario::ScenarioError),
    /// A file could not be read or written.
    #[error("{}: {message}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// A malformed input file.
    #[error("{}:{line}: {message}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line (0 when unknown).
        line: usize,
        /// What was wrong.
        message: String,
    },
    /// Invalid settings.
    #[error("{0}")]
    Invalid(String),
}

impl StudyError {
    pub(crate) fn io(path: impl Into<PathBuf>, e: impl std::fmt::Display) -> Self {
        StudyError::Io {
            path: path.into(),
            message: e.to_string(),
        }
    }
}

/// Result alias of the study crate.
pub type Result<T, E = StudyError> = std::result::Result<T, E>;

/// Mixes a seed with an index (SplitMix64 finaliser), so that every trial, trajectory and
/// condition gets its own independent, reproducible stream.
pub fn mix_seed(seed: u64, index: u64) -> u64 {
    let mut z = seed ^ index.wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Writes a file, creating its folder.
pub fn write_file(path: &std::path::Path, text: impl AsRef<[u8]>) -> Result<()> {
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).map_err(|e| StudyError::io(d, e))?;
    }
    std::fs::write(path, text).map_err(|e| StudyError::io(path, e))
}
