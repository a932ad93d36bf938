//! The one error type of the model crate.

use std::path::PathBuf;

/// Everything that can go wrong in the model crate. Variants name what was wrong and where,
/// so that a command line can print a single sentence for the user.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// A parameter (weight, preview time, time step, ...) that is NaN, infinite or out of range.
    #[error("invalid parameter {name} = {value}: {reason}")]
    InvalidParameter {
        /// Parameter name as the user knows it (e.g. "A", "preview").
        name: String,
        /// The offending value.
        value: f64,
        /// Why it is rejected.
        reason: &'static str,
    },
    /// A parameter list that could not be parsed (e.g. "A,B,C,D,E").
    #[error("invalid parameter list {input:?}: {reason}")]
    ParameterList {
        /// What the user wrote.
        input: String,
        /// Why it is rejected.
        reason: String,
    },
    /// A control grid that cannot be built.
    #[error("invalid control grid: {0}")]
    Grid(String),
    /// A course that cannot be built (too few points, bad numbers).
    #[error("invalid course: {0}")]
    Course(String),
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A malformed input file, with the position of the problem.
    #[error("{}:{line}{}: {message}", path.display(), column.map(|c| format!(":{c}")).unwrap_or_default())]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: u64,
        /// 1-based column (CSV field number or JSON column), when known.
        column: Option<u64>,
        /// What was wrong.
        message: String,
    },
}

impl ModelError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        ModelError::Io {
            path: path.into(),
            source,
        }
    }

    pub(crate) fn parse(
        path: impl Into<PathBuf>,
        line: u64,
        column: Option<u64>,
        message: impl Into<String>,
    ) -> Self {
        ModelError::Parse {
            path: path.into(),
            line,
            column,
            message: message.into(),
        }
    }
}

/// Result alias of the model crate.
pub type Result<T, E = ModelError> = std::result::Result<T, E>;

/// Checks that `value` is finite and non-negative.
pub(crate) fn check_non_negative(name: &str, value: f64) -> Result<f64> {
    if !value.is_finite() {
        return Err(ModelError::InvalidParameter {
            name: name.to_string(),
            value,
            reason: "must be a finite number",
        });
    }
    if value < 0.0 {
        return Err(ModelError::InvalidParameter {
            name: name.to_string(),
            value,
            reason: "must not be negative",
        });
    }
    Ok(value)
}

/// Checks that `value` is finite and strictly positive.
pub(crate) fn check_positive(name: &str, value: f64) -> Result<f64> {
    check_non_negative(name, value)?;
    if value == 0.0 {
        return Err(ModelError::InvalidParameter {
            name: name.to_string(),
            value,
            reason: "must be greater than zero",
        });
    }
    Ok(value)
}
