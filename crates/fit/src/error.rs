//! The error type of the fitting crate.

use std::path::PathBuf;

/// Everything that can go wrong while reading driving data or fitting it.
///
/// Each message is one sentence naming what was wrong and where (file and line where the
/// data came from a file).
#[derive(Debug, thiserror::Error)]
pub enum FitError {
    /// A sample or option had the wrong shape.
    #[error("{what}")]
    Shape {
        /// What was wrong.
        what: String,
    },
    /// A feature value was NaN or infinite.
    #[error(
        "sample {sample}, control {control}: feature {feature} is {value}, not a finite number"
    )]
    NonFinite {
        /// Sample index.
        sample: usize,
        /// Control index within the sample.
        control: usize,
        /// Feature name.
        feature: String,
        /// The offending value.
        value: f64,
    },
    /// Too little data to fit.
    #[error("{source_name}: {what}")]
    TooFewSamples {
        /// Where the data came from (a file name or a segment).
        source_name: String,
        /// What was wrong, e.g. "only 1 data row; at least 3 are needed".
        what: String,
    },
    /// A driving log or FCD file had bad content at a line.
    #[error("{}:{line}: {what}", path.display())]
    Data {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What was wrong there.
        what: String,
    },
    /// A file could not be read or parsed as a whole.
    #[error("{}: {what}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        what: String,
    },
    /// An invalid option value.
    #[error("{what}")]
    Config {
        /// What was wrong.
        what: String,
    },
    /// An error from the model crate (course, log, parameters).
    #[error(transparent)]
    Model(#[from] riskfield_model::ModelError),
}
